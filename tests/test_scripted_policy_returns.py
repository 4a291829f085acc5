"""scripts/scripted_policy_returns.py on the real Meta-World simulator: every policy gets a
row, the same seed gives the same numbers, the policies differ where the task's reward says
they must, and a task outside Meta-World is a one-line error."""
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SCRIPT = REPO / "scripts" / "scripted_policy_returns.py"
ROW = re.compile(r"^  (\S+)\s+(-?\d+\.\d) \[\s*(-?\d+\.\d),\s*(-?\d+\.\d)\]  success (\d\.\d)$")


def script(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True,
                          text=True, timeout=600, cwd=REPO)


def rows(stdout):
    return {m[1]: tuple(float(x) for x in m.groups()[1:])
            for m in map(ROW.match, stdout.splitlines()) if m}


def test_every_policy_scored_and_the_same_resets_repeat():
    first, second = script("--task", "metaworld/drawer-close", "--episodes", "2"), \
        script("--task", "metaworld/drawer-close", "--episodes", "2")
    assert first.returncode == 0, first.stderr[-2000:]
    got = rows(first.stdout)
    assert set(got) == {"uniform", "uniform-open", "uniform-closed", "still-open",
                        "still-closed", "saturated"}, first.stdout
    for mean, low, high, success in got.values():
        assert low <= mean <= high and 0.0 <= success <= 1.0
    assert rows(second.stdout) == got
    # The policies really differ: Meta-World v3's drawer-close reward multiplies its reaching
    # term by the gripper's closing (max(0, action[-1])), so a still hand with the gripper
    # open earns exactly 0 (the drawer starts open: no success), and with it closed earns more.
    assert got["still-open"] == (0.0, 0.0, 0.0, 0.0), first.stdout
    assert got["still-closed"][1] > 0.0, first.stdout


def test_a_task_outside_metaworld_is_one_line():
    proc = script("--task", "dmc/cheetah-run", "--episodes", "1")
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "a Meta-World task is needed" in proc.stderr
