"""`sd bench method-cost`: the projected run budget, and the timed parts of real pieces."""
from __future__ import annotations

import pytest

from sd.agent.config import make_config
from sd.agent.method_cost import method_cost, run_budget


def test_run_budget_of_the_cheetah_sd_configuration():
    cfg = make_config(size="cpu", steps=80_000, eval_every=8_000, eval_episodes=10, train_ratio=64,
                      prefill=2_500, sets=["agent.batch_length=32"])
    # 40,000 decisions, the first 1,250 prefill; 64 / (16 x 32) updates per decision after it;
    # evaluations at 0, 8k, ..., 80k of 10 episodes x 1,000 env steps
    assert run_budget(cfg, 1_000) == {"updates": 4_843, "train_env_steps": 80_000, "evaluations": 11,
                                      "eval_env_steps": 110_000}
    cut = make_config(size="cpu", steps=8_000, eval_every=4_000, eval_episodes=2, episode_limit=50)
    assert run_budget(cut, 1_000)["eval_env_steps"] == 3 * 2 * 100


@pytest.mark.parametrize("methods", [["dreamer", "as-input@corrupt-erode1"]])
def test_method_cost_times_each_part_of_each_method(methods):
    cfg = make_config(size="tiny", task="dmc/cartpole-swingup", render_quality="fast", steps=4_000,
                      eval_every=2_000, eval_episodes=2, threads=1)
    lines = []
    rows = method_cost(methods, cfg, rounds=2, updates=1, agent_steps=4, eval_episodes=2,
                       eval_length=3, mask_frames=2, progress=lines.append)
    assert [r["method"] for r in rows] == methods and len(lines) == 4
    dreamer, masked = rows
    for r in rows:
        assert r["s_per_update"] > 0 and r["ms_per_collected_env_step"] > 0
        assert all(len(v) == 2 for v in r["rounds"].values())
        assert r["projected_run_h"] == pytest.approx(r["update_h"] + r["collection_h"] + r["evaluation_h"])
        assert r["update_h"] == pytest.approx(r["updates"] * r["s_per_update"] / 3600)
    assert dreamer["ms_per_mask_frame"] == 0 and dreamer["evaluation_per_frame_masks_h"] is None
    assert masked["ms_per_mask_frame"] > 0 and masked["evaluation_per_frame_masks_h"] > 0
