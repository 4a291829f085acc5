"""scripts/open_loop_rewards.py on a tiny real run's checkpoint: its "real" column is the
replay's own rewards over the predicted steps, the model's three predictions are numbers,
the critic's return-to-go is the episodes' discounted rewards, and bad input is a
one-line error."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import TINY_RUN

REPO = Path(__file__).resolve().parent.parent
SCRIPT = REPO / "scripts" / "open_loop_rewards.py"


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


def test_real_column_is_the_replays_rewards(run_folder, tmp_path):
    sys.path.insert(0, str(SCRIPT.parent))
    import open_loop_rewards as olr

    agent, replay, cfg, step = olr.load_run(run_folder)
    assert 0 < step <= 300                                 # the last checkpoint of the run
    context, horizon = 4, 3
    batch = olr.windows(replay, replay.count, 4, context + horizon)
    assert not batch["is_first"][:, 1:].any()                 # each window inside one episode
    expected = float(batch["reward"][:, context:].mean())
    result = olr.predict(agent, batch, context, horizon)
    assert result["real"] == pytest.approx(expected, rel=1e-5)
    assert all(np.isfinite(result[k]) for k in ("teacher_forced", "open_loop", "imagined"))

    episodes = olr.whole_episodes(replay, replay.count, 3)
    assert len(episodes) >= 2                                  # 50-step episodes, >= 200 env steps
    for ep in episodes:
        assert ep["is_first"][0] and ep["is_last"][-1] and not ep["is_first"][1:].any()
    myopic = olr.critic_calibration(agent, episodes, discount=0.0)      # G_t = r_{t+1}
    rewards = np.concatenate([ep["reward"][1:] for ep in episodes])
    assert myopic["episode_return_to_go"] == pytest.approx(float(rewards.mean()), rel=1e-6)
    assert np.isfinite(olr.critic_calibration(agent, episodes, discount=0.997)["critic_value"])

    out = tmp_path / "olr.json"
    proc = script("--run", run_folder, "--windows", 4, "--context", context, "--horizon", horizon,
                  "--compare-at", 100, "--json", out)
    assert proc.returncode == 0, proc.stderr
    table = json.loads(out.read_text())
    assert [r["stretch"] for r in table["rows"]] == ["newest", "to 100"]
    assert table["rows"][0]["real"] == pytest.approx(expected, rel=1e-5)
    assert "open loop" in proc.stdout and "return-to-go" in proc.stdout
    assert "critic_value" in table["rows"][0]


def test_bad_input_is_one_line(run_folder, tmp_path):
    for args in (["--run", tmp_path], ["--run", run_folder, "--compare-at", 10**7],
                 ["--run", run_folder, "--horizon", 0]):
        proc = script(*args)
        assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
