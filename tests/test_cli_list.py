"""`sd list tasks|methods|mask-models|profiles` and the choices named in `--help`: the names
come from the registries the code uses (task table, method table, mask-spec parser,
configs/study/), each with its description, and `--help` stays torch-free."""
import subprocess
import sys

import pytest
import yaml

from analysis.study import DEFAULT_PROFILE, PROFILES_DIR, profile_names
from sd import catalogue, cli
from sd.envs import TASKS
from sd.envs.tasks import load_tasks
from sd.masks.base import FITTED_KINDS, parse_spec
from sd.masks.corrupted import OPS


def run_main(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def help_text(capsys, *argv) -> str:
    with pytest.raises(SystemExit) as exc:
        cli.main([*argv, "--help"])
    assert exc.value.code == 0
    return " ".join(capsys.readouterr().out.split())      # unwrapped


def rows(out: str) -> dict[str, str]:
    return dict(line.split(None, 1) for line in out.splitlines())


def test_list_tasks_names_every_task_with_its_description(capsys):
    code, out, _ = run_main(capsys, "list", "tasks")
    assert code == 0
    listed = rows(out)
    assert list(listed) == TASKS                               # one line each, table order
    # the paper's 12 (six DMC, cartpole-swingup-sparse among them; six Meta-World) + the
    # six Meta-World -sparse variants
    assert len([t for t in listed if not t.startswith("metaworld/") or not t.endswith("-sparse")]) == 12
    specs = load_tasks()
    for name, desc in listed.items():
        assert specs[name].env in desc and "relevance variants: default" in desc
    assert "Meta-World v3 drawer-open-v3, sparse reward" in listed["metaworld/drawer-open-sparse"]
    assert "with-ground" in listed["dmc/walker-run"]


def test_list_methods_marks_the_methods_that_take_a_mask_model(capsys):
    from sd.methods import load_method, method_names
    from sd.methods import method_table as _method_table
    assert catalogue.method_table is _method_table            # the same table sd.methods loads
    code, out, _ = run_main(capsys, "list", "methods")
    assert code == 0
    listed = rows(out)
    table = _method_table()
    for name in method_names():
        spec = load_method(name)
        key = name + ("[@MODEL]" if spec.mask_source == "model" else "")
        assert key in listed, key
        assert listed[key].startswith(table[name]["description"])
        if spec.mask_source == "model":
            assert f"takes @MODEL, default {spec.mask_model}" in listed[key]
    assert "dreamer[@MODEL]" not in listed and "sd-approx[@MODEL]" in listed
    from sd.baselines import method_owners
    provided = method_owners()                                  # every folder's methods (-star too)
    assert {"tia-star", "repo", "random"} <= set(provided)
    for method, info in provided.items():                       # study-only methods, said so
        assert f"lists {info.name} under `baselines:`; not a `sd train` method" in listed[method]


def test_list_mask_models_covers_every_kind_and_corruption(capsys):
    code, out, _ = run_main(capsys, "list", "mask-models")
    assert code == 0
    listed = rows(out)
    assert "(no description)" not in out
    assert {f"{k}-N" if k != "persam" else "persam-1" for k in FITTED_KINDS} <= set(listed)
    assert {f"corrupt-{op}{'P' if op in ('drop', 'flicker') else 'K'}" for op in OPS} <= set(listed)
    for desc in listed.values():                               # every example is a valid spec
        example = desc.rsplit("e.g. ", 1)[-1] if "e.g. " in desc else None
        if example:
            parse_spec(example)


def test_list_profiles_with_description_and_default(capsys):
    code, out, _ = run_main(capsys, "list", "profiles")
    assert code == 0
    listed = rows(out)
    assert [n for n in listed] == profile_names()
    assert f"{DEFAULT_PROFILE} (default)" in out
    smoke = yaml.safe_load((PROFILES_DIR / "smoke.yaml").read_text())
    assert " ".join(smoke["description"].split()).removeprefix("smoke profile: ") in listed["smoke"]
    assert "outputs in results/smoke/" in listed["smoke"]


def test_list_without_category_prints_every_category(capsys):
    code, out, _ = run_main(capsys, "list")
    assert code == 0
    for category in ("tasks", "methods", "mask-models", "profiles"):
        assert f"# {category}" in out
    assert "dmc/cheetah-run" in out and "sd-gt-ground" in out


def test_unknown_category_is_one_line_naming_the_choices():
    result = subprocess.run([sys.executable, "-m", "sd.cli", "list", "task"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr.splitlines() == [
        "sd: error: unknown list category 'task'; valid: mask-models, methods, profiles, tasks"]


def test_train_help_names_tasks_methods_and_sizes(capsys):
    text = help_text(capsys, "train")
    for task in TASKS:
        base = task.removesuffix("-sparse")
        assert task in text or f"{base}[-sparse]" in text, task
    for method in catalogue.method_table():
        assert method in text, method
    assert "optionally with @MODEL" in text and "segformer-N, persam-1, corrupt-OP" in text
    from sd.agent.config import SIZES
    assert "model size preset: " + " | ".join(f"{s} (paper)" if s == "s" else s for s in SIZES) in text
    assert "(default: s)" in text
    assert "cpu | cuda" in text and "fp32 | bf16" in text
    assert "`sd list tasks`" in text and "`sd list methods`" in text


@pytest.mark.parametrize("argv, expected", [
    (("envs", "preview"), ["metaworld/door-open[-sparse]", "default | with-ground",
                           "train | test", "segmentation | colorkey"]),
    (("masks", "examples"), ["dmc/walker-run", "default | with-ground"]),
    (("masks", "fit"), ["segformer | persam"]),
    (("masks", "eval"), ["dmc/reacher-easy", "corrupt-drop0.3", "corrupt-drop0.2+erode1"]),
    (("bench", "agent"), ["tiny, ", "xs, s, m", "dmc/cheetah-run"]),
])
def test_other_helps_name_their_choices(capsys, argv, expected):
    text = help_text(capsys, *argv)
    for item in expected:
        assert item in text, (argv, item)


def test_help_does_not_import_torch():
    code = ("import sys, sd.cli; sd.cli.build_parser().format_help(); "
            "assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
