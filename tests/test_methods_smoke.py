"""Every method of configs/methods.yaml trains end to end on a tiny model (real env, real
mask pipeline) and logs the metrics its wiring promises, all finite (issue: SD methods)."""
import math

import pytest

from sd.cli import main
from sd.methods import load_method, method_names
from tests.helpers import rows

# Methods with a mask model use a corrupted GT source here: it needs no fitting, so the
# test exercises the mask-model path (obs hook -> replay -> objective) in seconds.
MASK_MODEL = "corrupt-drop0.3+erode1"
COMMON = ["--size", "tiny", "--render-quality", "fast", "--threads", "1", "--no-progress",
          "--eval-episodes", "1", "--log-every", "100", "--prefill", "100", "--train-ratio", "32",
          "--eval-every", "1000", "--set", "episode_limit=50", "--set", "agent.batch_size=4",
          "--set", "agent.batch_length=16"]


def run_name(base):
    return f"{base}@{MASK_MODEL}" if load_method(base).mask_source == "model" else base


@pytest.mark.slow
@pytest.mark.parametrize("base", method_names())
def test_every_method_trains_and_logs_its_metrics(tmp_path, base):
    method = run_name(base)
    spec = load_method(method)
    task = "dmc/cheetah-run" if spec.relevance == "with-ground" else "dmc/cartpole-swingup"
    out = tmp_path / "run"
    assert main(["train", "--task", task, "--method", method, "--seed", "0", "--steps", "200",
                 "--out", str(out), *COMMON]) == 0
    metrics = rows(out / "metrics.jsonl")
    last = metrics[-1]
    expected = {"loss/image", "loss/reward", "loss/cont", "loss/dyn", "loss/rep"}
    if spec.mask_source == "model":
        expected |= {"mask/iou_fm", "mask/precision_fm", "mask/recall_fm"}
    if spec.rgb_target == "masked":
        expected |= {"mask/precision_dec", "mask/recall_dec"}
    if spec.mask_head:
        expected |= {"loss/mask", "mask/iou_head"}
    if spec.selective_l2:
        expected |= {"mask/selective_drop_frac"}
    assert expected <= set(last), expected - set(last)
    assert ("loss/mask" in last) == spec.mask_head
    for key in expected:
        assert math.isfinite(last[key]), (key, last[key])
    evals = rows(out / "eval.jsonl")
    assert all(math.isfinite(r["return_mean"]) for r in evals)
    if spec.mask_source == "model":     # test-time episodic IoU of the mask model vs GT
        assert all(0.0 <= r["iou_mean"] <= 1.0 for r in evals)
    assert list((out / "qual").glob("*.png"))
