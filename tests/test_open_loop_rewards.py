"""scripts/open_loop_rewards.py on a tiny real run's checkpoint: its "real" column is the
replay's own rewards over the predicted steps, its open loop starts where filtering would
(the same deterministic state), env steps map to replay indices exactly, the critic's
return-to-go is the episodes' discounted rewards, the replay folder is left as it was, and
bad input is a one-line error."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.helpers import TINY_RUN

REPO = Path(__file__).resolve().parent.parent
SCRIPT = REPO / "scripts" / "open_loop_rewards.py"
sys.path.insert(0, str(SCRIPT.parent))
import open_loop_rewards as olr  # noqa: E402


def script(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True,
                          text=True, timeout=600, cwd=REPO)


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("olr") / "run"
    proc = subprocess.run([sys.executable, "-m", "sd.cli", "train", "--task", "dmc/cartpole-swingup",
                           "--method", "dreamer", "--seed", "0", "--steps", "300", *TINY_RUN,
                           "--set", "keep_checkpoint=true", "--out", str(out)],
                          capture_output=True, text=True, timeout=900, cwd=REPO)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out


def test_columns_against_the_replay_and_the_model(run_folder):
    files = sorted((run_folder / "ckpt" / "replay").glob("*.npz"))
    agent, replay, cfg, counters = olr.load_run(run_folder)
    assert sorted((run_folder / "ckpt" / "replay").glob("*.npz")) == files     # read-only
    assert 0 < counters["step"] <= 300                      # the run's last checkpoint
    context, horizon = 4, 3
    batch = olr.windows(replay, replay.count, 4, context + horizon)
    assert not batch["is_first"][:, 1:].any()                 # each window inside one episode
    result = olr.predict(agent, batch, context, horizon)
    assert result["real"] == pytest.approx(float(batch["reward"][:, context:].mean()), rel=1e-5)
    assert all(np.isfinite(result[k]) for k in ("teacher_forced", "open_loop", "imagined"))

    # the open loop's first step is the filter's step without the frame: the same GRU state
    b = {k: torch.as_tensor(v) for k, v in batch.items()}
    with torch.no_grad():
        h, z, _, _ = agent.wm.rssm.observe(agent.wm.embed(b), b["action"], b["is_first"])
        h1, _, _ = agent.wm.rssm.img_step(h[:, context - 1], z[:, context - 1], b["action"][:, context - 1])
    torch.testing.assert_close(h1, h[:, context], rtol=1e-5, atol=1e-6)


def test_env_steps_map_to_replay_indices(run_folder):
    _, replay, cfg, counters = olr.load_run(run_folder)
    last = np.flatnonzero(np.concatenate([c["is_last"] for _, c in sorted(replay.chunks.items())])[:replay.count])
    episode_env_steps = 2 * 50                               # episode_limit 50 agent steps, repeat 2
    assert len(last) >= 1
    # the end of the first episode: past its final (is_last) transition
    assert olr.replay_index_at(replay, counters["decisions"], cfg.action_repeat, episode_env_steps) == last[0] + 1
    # a step inside it: one transition per agent step
    assert olr.replay_index_at(replay, counters["decisions"], cfg.action_repeat, 20) == 10
    assert olr.replay_index_at(replay, counters["decisions"], cfg.action_repeat, 10**9) == replay.count


def test_critic_calibration(run_folder):
    agent, replay, _, _ = olr.load_run(run_folder)
    episodes = olr.whole_episodes(replay, replay.count, 3)
    assert len(episodes) >= 2                                  # 50-step episodes, >= 200 env steps
    for ep in episodes:
        assert ep["is_first"][0] and ep["is_last"][-1] and not ep["is_first"][1:].any()
    # an end that cuts off an episode's final transition leaves that episode out
    last = np.flatnonzero(np.concatenate([c["is_last"] for _, c in sorted(replay.chunks.items())])[:replay.count])
    cut = olr.whole_episodes(replay, int(last[-1]), 3)
    np.testing.assert_array_equal(cut[0]["reward"], olr.whole_episodes(replay, int(last[-2]) + 1, 1)[0]["reward"])

    r = np.array([0.0, 1.0, 2.0, 4.0])
    np.testing.assert_allclose(olr.discounted_to_go(r, 8.0, 0.5), [1 + 0.5 * (2 + 0.5 * (4 + 0.5 * 8)),
                                                                  2 + 0.5 * (4 + 0.5 * 8), 4 + 0.5 * 8])
    myopic = olr.critic_calibration(agent, episodes, discount=0.0)       # G_t = r_{t+1}
    rewards = np.concatenate([ep["reward"][1:] for ep in episodes])
    assert myopic["return_to_go_critic"] == pytest.approx(float(rewards.mean()), rel=1e-6)
    assert myopic["return_to_go_stationary"] == pytest.approx(float(rewards.mean()), rel=1e-6)
    assert np.isfinite(olr.critic_calibration(agent, episodes, discount=0.997)["critic_value"])


def test_command_line(run_folder, tmp_path):
    out = tmp_path / "olr.json"
    proc = script("--run", run_folder, "--windows", 4, "--context", 4, "--horizon", 3,
                  "--compare-at", 100, "--json", out)
    assert proc.returncode == 0, proc.stderr
    table = json.loads(out.read_text())
    assert [r["stretch"] for r in table["rows"]] == ["newest", "to 100"]
    assert all("critic_value" in r for r in table["rows"])     # the episode ending at 100 included
    assert "open loop" in proc.stdout and "to-go (critic)" in proc.stdout

    for args in (["--run", tmp_path], ["--run", run_folder, "--compare-at", 10**7],
                 ["--run", run_folder, "--horizon", 0]):
        proc = script(*args)
        assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
