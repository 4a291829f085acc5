"""Mask pipeline steps on the real distracted envs: example collection (deterministic, masks
are the env's GT), the quality report, the CLI end to end."""
import csv
import json

import numpy as np
import pytest

import sd.envs
from sd.cli import main
from sd.errors import UserError
from sd.masks.examples import collect_examples, load_examples, reset_seed, save_examples
from sd.masks.steps import eval_model

TASK = "dmc/cartpole-swingup"


def test_one_example_is_an_initial_state_with_the_env_gt_mask():
    ex = collect_examples(TASK, 1, seed=3)
    assert ex.images.shape == (1, 64, 64, 3) and ex.masks.dtype == bool and ex.steps.tolist() == [0]
    env = sd.envs.make(TASK, distracted=True, split="train", seed=3)
    obs, _ = env.reset(seed=ex.meta["examples"][0]["reset_seed"])
    env.close()
    assert ex.meta["examples"][0]["reset_seed"] == reset_seed(3, 0)
    assert (ex.images[0] == obs["image"]).all() and (ex.masks[0] == obs["mask"]).all()
    assert (ex.parts[0] == obs["parts"]).all() and ex.masks[0].any()


def test_random_agent_examples_are_deterministic_and_replay_to_the_gt(tmp_path):
    a = collect_examples(TASK, 3, seed=1, horizon=15)
    b = collect_examples(TASK, 3, seed=1, horizon=15)
    for key in ("images", "masks", "parts", "steps", "actions", "backgrounds"):
        assert (getattr(a, key) == getattr(b, key)).all(), key
    assert (a.steps >= 1).all() and len(set(a.steps.tolist())) > 1
    assert (a.masks == (a.parts > 0)).all()
    # replay the recorded actions: the saved frame and mask are the env's at that state
    env = sd.envs.make(TASK, distracted=True, split="train", seed=1)
    offsets = np.concatenate([[0], np.cumsum(a.steps)])
    for i, record in enumerate(a.meta["examples"]):
        obs, _ = env.reset(seed=record["reset_seed"])
        for action in a.actions[offsets[i]:offsets[i + 1]]:
            obs, *_ = env.step(action)
        assert (obs["mask"] == a.masks[i]).all() and (obs["image"] == a.images[i]).all()
    env.close()
    c = collect_examples(TASK, 3, seed=2, horizon=15)
    assert (c.images != a.images).any()
    save_examples(a, tmp_path / "ex")
    loaded = load_examples(tmp_path / "ex")
    assert (loaded.masks == a.masks).all() and loaded.meta["task"] == TASK
    from PIL import Image
    sheet = np.asarray(Image.open(tmp_path / "ex" / "contact_sheet.png"))
    assert sheet.shape == (3 * 192 + 16, 3 * 192 + 16, 3)


def test_eval_of_corrupted_gt_measures_what_it_should(tmp_path):
    ident = eval_model(TASK, tmp_path / "ident.csv", spec="corrupt-flicker0", frames=6, log=lambda s: None)
    assert ident["iou"] == 1.0 and ident["recall"] == 1.0 and ident["frames"] == 6
    assert ident["frame_iou_mean"] == ident["frame_iou_p10"] == 1.0 and ident["empty_pred_frac"] == 0.0
    gone = eval_model(TASK, tmp_path / "gone.csv", spec="corrupt-flicker1", frames=6, log=lambda s: None)
    assert gone["recall"] == 0.0 and gone["iou"] == 0.0
    assert gone["frame_iou_mean"] == 0.0 and gone["empty_pred_frac"] == 1.0
    # each relevant part's recall: all of it kept by the GT, none by the empty mask; the
    # parts' shares add up to the GT mask's share of the same frames' pixels
    from sd.masks.evaluate import collect_test_frames
    _, masks, _, names = collect_test_frames(TASK, 6)
    kept, lost = json.loads(ident["part_recall"]), json.loads(gone["part_recall"])
    assert list(kept) == list(names) == ["cart", "pole"]
    assert all(v["recall"] == 1.0 for v in kept.values()) and all(v["recall"] == 0.0 for v in lost.values())
    assert abs(sum(v["share"] for v in kept.values()) - masks.mean()) < 1e-5
    with open(tmp_path / "ident.csv") as f:
        assert json.loads(next(csv.DictReader(f))["part_recall"]) == kept
    eroded = eval_model(TASK, tmp_path / "erode.csv", spec="corrupt-erode1", frames=6, log=lambda s: None)
    assert eroded["precision"] == 1.0 and eroded["recall"] < 1.0
    rows = list(csv.DictReader(open(tmp_path / "erode.csv")))
    assert len(rows) == 1 and rows[0]["spec"] == "corrupt-erode1" and rows[0]["task"] == TASK
    with pytest.raises(UserError, match="unknown task"):
        eval_model("dmc/nope", tmp_path / "x.csv", spec="corrupt-erode1", frames=2)


@pytest.mark.slow
def test_cli_examples_fit_eval_and_fit_cache(tmp_path, capsys):
    ex, model, out = tmp_path / "ex", tmp_path / "model", tmp_path / "q.csv"
    assert main(["masks", "examples", "--task", TASK, "--n", "2", "--seed", "0", "--out", str(ex)]) == 0
    assert main(["masks", "fit", "--model", "segformer", "--examples", str(ex), "--out", str(model),
                 "--steps", "3"]) == 0
    assert main(["masks", "fit", "--model", "segformer", "--examples", str(ex), "--out", str(model),
                 "--steps", "3"]) == 0
    assert "cached" in capsys.readouterr().out
    assert main(["masks", "eval", "--model-dir", str(model), "--task", TASK, "--frames", "4",
                 "--out", str(out)]) == 0
    row = next(csv.DictReader(open(out)))
    assert row["name"] == "segformer-2 (offline, no pretraining)" and float(row["fit_seconds"]) > 0
    assert 0.0 <= float(row["iou"]) <= 1.0
    # wrong task for the model, and PerSAM without weights: one-line errors, exit code 2
    assert main(["masks", "eval", "--model-dir", str(model), "--task", "dmc/walker-run",
                 "--frames", "2", "--out", str(out)]) == 2
    assert "fitted on dmc/cartpole-swingup" in capsys.readouterr().err


def test_cli_persam_without_weights_fails_clearly(tmp_path, capsys, monkeypatch):
    import huggingface_hub
    monkeypatch.delenv("SD_SAM_WEIGHTS", raising=False)
    monkeypatch.setattr(huggingface_hub, "try_to_load_from_cache", lambda *a, **k: None)
    ex = collect_examples(TASK, 1, seed=0)
    save_examples(ex, tmp_path / "ex")
    rc = main(["masks", "fit", "--model", "persam", "--examples", str(tmp_path / "ex"),
               "--out", str(tmp_path / "m")])
    err = capsys.readouterr().err
    assert rc == 2 and "PerSAM needs SAM weights: pass --weights DIR" in err
    assert err.count("\n") == 1 and not (tmp_path / "m" / "model.json").exists()
