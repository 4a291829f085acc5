"""Train TIA (baselines/tia/README.md) on the suite's DreamerV3 core: the flags and run
folder of `sd train`; method `tia` on the distracted env, `tia-star` on the clean one.

    .venv/bin/python baselines/tia/train.py --task dmc/cheetah-run --method tia \
        --steps 1000000 --out runs/tia-cheetah [--set baseline.disen_rec_scale=1.5]

TIA runs on DMC tasks only (the SD paper leaves it out of Meta-World); any other task
stops at once with one line.
"""
import functools
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))   # the repository (sd.*)

from sd.agent.baseline import baseline_spec, main  # noqa: E402
from sd.errors import UserError  # noqa: E402
from sd.runtime import load_sibling  # noqa: E402

_tia = load_sibling(__file__, "tia")                  # this folder's tia.py
TERMS, Hyper, TIAAgent, loss_scales = _tia.TERMS, _tia.Hyper, _tia.TIAAgent, _tia.loss_scales

NAME = "tia"


def check_task(task: str) -> None:
    """TIA is DMC only (`suites:` of baseline.yaml): a Meta-World (or any non-DMC) task is a
    one-line error."""
    from sd.baselines import load_baseline

    folder = load_baseline(NAME, Path(__file__).resolve().parents[1])
    if not folder.supports(task):
        import sd.envs
        valid = [t for t in sd.envs.TASKS if folder.supports(t)]
        raise UserError(f"tia does not run on task {task!r} (the SD paper leaves TIA out of "
                        f"Meta-World); valid: {', '.join(valid)}")


def build(cfg, hyper: Hyper):
    """-> (MethodSpec, agent factory). No core image decoder (rgb_target none): TIA's own
    composite term is the image likelihood. Adds TIA's loss scales to cfg.agent."""
    check_task(cfg.task)
    spec = baseline_spec(cfg.method, NAME, "TIA: task and distractor world models, composite "
                         "reconstruction, adversarial reward head (V3 backbone)", rgb_target="none")
    scales = loss_scales(hyper, cfg.agent.loss_scales)
    assert set(scales) == set(TERMS)
    cfg.agent.loss_scales.update(scales)
    return spec, functools.partial(TIAAgent, hyper=hyper)


if __name__ == "__main__":
    sys.exit(main(NAME, Hyper, build))
