"""A baseline that is only a policy (sd.agent.policy_baseline): a few lines of policy get
the evaluation protocol and the run-folder contract, on the real simulators."""
import json

import numpy as np
import pytest
import yaml

import sd.envs
from sd.agent import rundir
from sd.agent.policy_baseline import main


def zeros(action_space, rng):
    return lambda obs: np.zeros(action_space.shape, np.float32)


def test_a_constant_policy_is_evaluated_at_every_step_on_the_test_split(tmp_path):
    out = tmp_path / "run"
    args = ["--task", "dmc/cartpole-swingup", "--seed", "2", "--steps", "20", "--eval-every", "10",
            "--eval-episodes", "2", "--episode-limit", "6", "--render-quality", "fast", "--out", str(out)]
    assert main("zeros", zeros, args) == 0
    rows = [json.loads(line) for line in (out / rundir.EVALS).read_text().splitlines()]
    assert [r["step"] for r in rows] == [0, 10, 20]
    assert all(r["length_mean"] == 6 and len(r["returns"]) == 2 for r in rows)
    assert all("success_rate" not in r for r in rows)                 # DMC: no success
    # the same episodes stepped here: the test env with evaluation's seed offset, zero actions
    env = sd.envs.make("dmc/cartpole-swingup", distracted=True, split="test", seed=10_002,
                       render_quality="fast", with_mask=False)
    expected = []
    for _ in range(6):
        env.reset()
        expected.append(sum(env.step(np.zeros(env.action_space.shape, np.float32))[1] for _ in range(6)))
    env.close()
    got = [x for r in rows for x in r["returns"]]
    assert got == pytest.approx(expected, abs=1e-9)
    assert yaml.safe_load((out / rundir.CONFIG).read_text())["baseline"] == "zeros"
    assert json.loads((out / rundir.DONE).read_text())["evaluations"] == 3
    assert json.loads((out / rundir.PROVENANCE).read_text())["device"] == "cpu"


def test_on_meta_world_each_episode_says_whether_it_succeeded(tmp_path):
    out = tmp_path / "run"
    args = ["--task", "metaworld/drawer-close", "--steps", "0", "--eval-every", "1",
            "--eval-episodes", "2", "--episode-limit", "3", "--render-quality", "fast", "--out", str(out)]
    assert main("zeros", zeros, args) == 0
    (row,) = [json.loads(line) for line in (out / rundir.EVALS).read_text().splitlines()]
    # three steps of no motion do not close an open drawer
    assert row["successes"] == [False, False] and row["success_rate"] == 0.0


def test_a_bad_task_is_one_line_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["--task", "dmc/nope", "--steps", "10", "--eval-every", "5", "--eval-episodes", "1",
            "--out", str(out)]
    assert main("zeros", zeros, args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("zeros baseline: error: unknown task 'dmc/nope'") and "\n" not in err
    assert not out.exists()


def test_each_evaluation_is_written_as_it_ends_and_done_only_at_the_end(tmp_path):
    """A run in progress shows its evaluations so far (what `sd status` reads); one cut
    short (here: the policy fails in the second evaluation) keeps them and has no `done`."""
    out = tmp_path / "run"
    calls = {"n": 0}

    def breaks_later(action_space, rng):
        def act(obs):
            calls["n"] += 1
            if calls["n"] > 2 * 4:                       # the first evaluation: 2 episodes x 4 steps
                raise RuntimeError("policy broke")
            return np.zeros(action_space.shape, np.float32)
        return act

    args = ["--task", "dmc/cartpole-swingup", "--steps", "20", "--eval-every", "10", "--eval-episodes", "2",
            "--episode-limit", "4", "--render-quality", "fast", "--out", str(out)]
    with pytest.raises(RuntimeError, match="policy broke"):
        main("breaks", breaks_later, args)
    rows = [json.loads(line) for line in (out / rundir.EVALS).read_text().splitlines()]
    assert [r["step"] for r in rows] == [0] and len(rows[0]["returns"]) == 2
    assert not (out / rundir.DONE).exists()
