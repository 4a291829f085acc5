"""The peer check (analysis/peer_check.py): our mean test return against a second
implementation's seed range, on hand-made evaluations whose answer is known."""
import json

import pandas as pd
import pytest

from analysis import peer_check, pipeline
from analysis.study import load_study
from sd.errors import UserError

TASK = "dmc/cheetah-run"


def evals(rows):
    """rows: (method, seed, step, return) -> the tidy evals frame."""
    return pd.DataFrame([{"task": TASK, "method": m, "seed": s, "step": t, "return_mean": float(r)}
                         for m, s, t, r in rows])


# ours at 0, 10, 20, 30 (budget 30: 20 and 30 are compared); the peer at 5, 15, 25, 35
OURS = [("ours", 0, 0, 5), ("ours", 1, 0, 7), ("ours", 0, 10, 9), ("ours", 1, 10, 11),
        ("ours", 0, 20, 40), ("ours", 1, 20, 60), ("ours", 0, 30, 10), ("ours", 1, 30, 20)]
PEER = [("peer", 0, 5, 0), ("peer", 0, 15, 40), ("peer", 0, 25, 60), ("peer", 0, 35, 80),
        ("peer", 1, 5, 0), ("peer", 1, 15, 20), ("peer", 1, 25, 40), ("peer", 1, 35, 100)]


def test_statuses_against_the_interpolated_seed_range():
    rows = peer_check.compare(evals(OURS + PEER), "ours", "peer", [TASK])
    assert rows.step.tolist() == [20, 30]                       # steps 0 and 10 are in the first third
    at20, at30 = rows.iloc[0], rows.iloc[1]
    # at 20 the peer's seeds are halfway between 15 and 25: 50 and 30; ours 50 -> within
    assert (at20.peer_min, at20.peer_max, at20.ours_mean, at20.status) == (30.0, 50.0, 50.0, "within")
    # at 30 both seeds are at 70 (halfway from 60 to 80 and from 40 to 100); ours 15 -> below
    assert (at30.peer_min, at30.peer_max, at30.status) == (70.0, 70.0, "below")
    assert at30.ours_seeds == 2 and at30.peer_seeds == 2
    assert peer_check.verdict(rows) == "fail"
    up = [(m, s, t, r + 100 if t == 30 else r) for m, s, t, r in OURS]
    rows = peer_check.compare(evals(up + PEER), "ours", "peer", [TASK])
    assert rows.status.tolist() == ["within", "above"] and peer_check.verdict(rows) == "pass"
    # a budget below our last evaluation (a longer run cut at the study's steps)
    assert peer_check.compare(evals(up + PEER), "ours", "peer", [TASK], budget=20).step.tolist() == [10, 20]
    # compare everything after the start instead of the first third
    assert peer_check.compare(evals(up + PEER), "ours", "peer", [TASK], after=0.0).step.tolist() == [10, 20, 30]


def test_what_is_not_a_number_is_no_evidence_and_the_budget_must_be_reached():
    nan = float("nan")
    ours = [(m, sd, t, nan if (sd, t) == (0, 20) else r) for m, sd, t, r in OURS]   # a diverged row
    peer = PEER + [("peer", 2, 5, nan), ("peer", 2, 35, nan)]                      # a NaN seed
    rows = peer_check.compare(evals(ours + peer), "ours", "peer", [TASK])
    # at 20 our seed 0 is NaN: the mean is seed 1's (60, above 30-50), over 1 seed; the NaN
    # peer seed is left out of the range: no "within" from a comparison with NaN
    assert rows.status.tolist() == ["above", "below"] and rows.ours_seeds.tolist() == [1, 2]
    assert rows.peer_seeds.tolist() == [2, 2] and rows.peer_min[1] == 70.0
    gone = [(m, sd, t, nan if t == 20 else r) for m, sd, t, r in OURS]            # both seeds
    assert peer_check.compare(evals(gone + PEER), "ours", "peer", [TASK]).status.tolist() == ["no data", "below"]
    up = [(m, sd, t, r + 100 if t == 30 else r) for m, sd, t, r in OURS]
    assert peer_check.verdict(peer_check.compare(evals(up + PEER), "ours", "peer", [TASK])) == "pass"
    # a budget beyond our last evaluation: a last row says so, and the verdict waits
    rows = peer_check.compare(evals(up + PEER), "ours", "peer", [TASK], budget=40)
    assert rows.step.tolist() == [20, 30, 40] and rows.status.tolist()[-1] == "not reached"
    assert peer_check.verdict(rows) == "incomplete"


def metrics(rows):
    """rows: (method, seed, step, training return) -> the tidy metrics frame."""
    return pd.DataFrame([{"task": TASK, "method": m, "seed": s, "step": t, "train/return": float(r)}
                         for m, s, t, r in rows])


def test_training_returns_over_the_stretch_before_each_evaluation():
    train = metrics([("ours", 0, 15, 30), ("ours", 0, 20, 50), ("ours", 1, 18, 40), ("ours", 1, 30, 5),
                     ("ours", 0, 30, 15),
                     ("peer", 0, 12, 10), ("peer", 0, 19, 20), ("peer", 0, 28, 1), ("peer", 0, 31, 1),
                     ("peer", 1, 16, 60), ("peer", 1, 29, 2)])           # seed 1's log ends at 29
    rows = peer_check.compare(evals(OURS + PEER), "ours", "peer", [TASK], metrics=train)
    at20, at30 = rows.iloc[0], rows.iloc[1]
    # (10, 20]: ours seed 0 mean(30, 50) = 40, seed 1 40 -> 40; the peer 15 and 60 -> within
    assert (at20.train_ours, at20.train_peer_min, at20.train_peer_max, at20.train_status) == (40.0, 15.0, 60.0, "within")
    # (20, 30]: ours mean(15, 5) = 10; only peer seed 0 reaches 30: mean(1, 1) -> above
    assert (at30.train_ours, at30.train_peer_min, at30.train_status) == (10.0, 1.0, "above")
    assert peer_check.verdict(rows, "train_status") == "pass" and peer_check.verdict(rows) == "fail"
    bare = peer_check.compare(evals(OURS + PEER), "ours", "peer", [TASK])   # no metrics given
    assert bare.train_status.tolist() == ["no data", "no data"] and peer_check.verdict(bare, "train_status") == "incomplete"


def test_a_peer_that_has_not_evaluated_that_far():
    short = [r for r in PEER if not (r[1] == 1 and r[2] == 35)]     # seed 1 stops at 25
    rows = peer_check.compare(evals(OURS + short), "ours", "peer", [TASK])
    assert rows.peer_seeds.tolist() == [2, 1]                   # only seed 0 brackets step 30
    up = [(m, s, t, r + 100 if t == 30 else r) for m, s, t, r in OURS]
    early = [r for r in PEER if r[2] <= 25]                     # neither seed past 25
    rows = peer_check.compare(evals(up + early), "ours", "peer", [TASK])
    assert rows.status.tolist() == ["within", "no peer"] and peer_check.verdict(rows) == "incomplete"
    assert peer_check.verdict(peer_check.compare(evals(up), "ours", "peer", [TASK])) == "incomplete"
    assert peer_check.compare(evals(PEER), "ours", "peer", [TASK]).empty     # none of ours yet


def write_run(root, method, seed, rows, policy):
    run = root / TASK.replace("/", "-") / method / f"seed{seed}"
    run.mkdir(parents=True)
    (run / "eval.jsonl").write_text("".join(json.dumps({"step": t, "return_mean": r, "returns": [r]}) + "\n"
                                            for _, _, t, r in rows))
    (run / "config.yaml").write_text(f"eval_policy: {policy}\n")
    (run / "metrics.jsonl").write_text("".join(json.dumps({"step": t, "train/return": r / 2}) + "\n"
                                               for _, _, t, r in rows))
    (run / "done").write_text("{}")
    return {"task": TASK, "method": method, "seed": seed, "dir": str(run)}


def test_the_pipeline_table_in_every_format(tmp_path):
    runs = [write_run(tmp_path, m, s, [r for r in OURS + PEER if r[0] == name and r[1] == s],
                      "sample" if name == "ours" else "mode")
            for name, m in (("ours", "dreamer-star"), ("peer", "dreamerv3-torch")) for s in (0, 1)]
    params = {"runs": runs, "spec": {"title": "Peer", "kind": "peer-check"}, "steps": {"dreamer-star": 30},
              "methods": ["dreamer-star", "dreamerv3-torch"], "tasks": [TASK], "profile": "learn-check",
              "description": "hand-made", "budget": ["30 env steps"], "analysis": {}}
    out = {ext: tmp_path / f"t.{ext}" for ext in ("md", "tex", "csv", "html")}
    pipeline.make_table(params, out)
    md = out["md"].read_text()
    assert md.startswith("# Peer") and "## Cheetah Run: fail (training returns: fail)" in md
    # training returns (half the evaluation numbers here): ours at 20 mean(20, 30) = 25 against
    # the peer's (10, 20] rows, 20 and 10; at 30 ours 7.5 against 30 and 20
    assert "| 20 | 50.0 (2) | 30.0–50.0 (2) | within | 25.0 / 10.0–20.0 | above |" in md
    assert "| 30 | 15.0 (2) | 70.0–70.0 (2) | below | 7.5 / 20.0–30.0 | below |" in md
    assert "Evaluation policy: Dreamer* sample, " in md and " mode (a sampled policy" in md
    assert "first 33% of the budget (30 env steps)" in md and "30 env steps" in md
    assert pd.read_csv(out["csv"]).status.tolist() == ["within", "below"]
    assert "<td>below</td>" in out["html"].read_text()
    tex = out["tex"].read_text()
    assert tex.count(r"\begin{tabular}") == 1 and "Cheetah Run: fail" in tex and "30.0--50.0" in tex
    assert tex.count("{") == tex.count("}")
    pipeline.make_table({**params, "steps": {"dreamer-star": 40}}, out)   # runs short of the budget
    assert "| 40 | – (0) | – | not reached |" in out["md"].read_text()


def test_config_errors_are_one_line():
    def study(**table):
        return {"profile": "learn-check", "tables": {"p": {"title": "p", "experiments": ["cheetah"], **table}}}
    with pytest.raises(UserError, match=r"a peer-check table compares two different methods, \[ours, peer\]") as info:
        load_study(study(kind="peer-check", methods=["dreamer-star", "dreamerv3-torch", "random"]))
    assert "\n" not in str(info.value)
    with pytest.raises(UserError, match="non-unique"):                   # the schema's check
        load_study(study(kind="peer-check", methods=["dreamer-star", "dreamer-star"]))
    with pytest.raises(UserError, match="only a peer-check table has it"):
        load_study(study(after=0.5))
    with pytest.raises(UserError, match="kind"):
        load_study(study(kind="peer"))
    table = load_study({"profile": "learn-check"}).tables["peer-check"]
    assert table.kind == "peer-check" and table.methods == ("dreamer-star", "dreamerv3-torch")
