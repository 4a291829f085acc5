"""How far a run's critic is from the values it is trained towards, read from its
metrics.jsonl alone (no checkpoint, no torch): issue 37's question of why the critic
under-estimates the return.

Every update logs, over the same imagined states, the critic's mean value
(`critic/value`), the mean lambda-return it regresses on (`actor/ret`) and the mean
imagined reward per step (`actor/imag_reward`). Per stretch of `--every` env steps this
prints:
  value, target     the two means, and gap = target - value (a critic that keeps up with
                    its targets has gap ~0; a positive gap that does not shrink is a lag)
  rise/update       how fast the value climbs over the stretch (per update)
  updates per gap   gap / rise: how many updates the critic takes to close one gap
  of stationary     value / (imagined reward / (1 - discount)): the value as a fraction
                    of what a policy earning that reward for ever is worth; the critic's
                    fixed point with a 1/(1 - discount) = horizon-step discount is ~1

    python scripts/critic_lag.py docs/results/cheetah-sd/dmc-cheetah-run/sd-approx@segformer-5/seed1 [--every 8000]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sd.errors import UserError  # noqa: E402

KEYS = ("updates", "critic/value", "actor/ret", "actor/imag_reward")


def discount_of(run: Path) -> float:
    """The run's discount from its config.yaml (agent.horizon: discount = 1 - 1/horizon)."""
    import yaml
    from sd.agent import rundir

    path = run / rundir.CONFIG
    if not path.is_file():
        raise UserError(f"{run}: no {rundir.CONFIG} (a run folder has one)")
    try:
        config = yaml.safe_load(path.read_text()) or {}
        return 1.0 - 1.0 / float(((config.get("agent") or {}).get("horizon", 333.0)))
    except (yaml.YAMLError, AttributeError, TypeError, ValueError, ZeroDivisionError):
        raise UserError(f"{path}: not a run's config (no number at agent.horizon)") from None


def stretches(rows: list[dict], every: int, discount: float) -> list[dict]:
    """One summary per stretch of `every` env steps that holds >= 2 logged updates."""
    rows = [r for r in rows if all(r.get(k) is not None for k in KEYS)]
    out = []
    for start in range(0, int(max((r["step"] for r in rows), default=0)) + 1, every):
        part = [r for r in rows if start < r["step"] <= start + every]
        if len(part) < 2:
            continue
        first, last = part[0], part[-1]
        value = sum(r["critic/value"] for r in part) / len(part)
        target = sum(r["actor/ret"] for r in part) / len(part)
        reward = sum(r["actor/imag_reward"] for r in part) / len(part)
        updates = last["updates"] - first["updates"]
        rise = (last["critic/value"] - first["critic/value"]) / updates if updates else float("nan")
        gap = target - value
        out.append({"steps": (start, start + every), "updates": last["updates"], "value": value,
                    "target": target, "gap": gap, "rise": rise,
                    "updates_per_gap": gap / rise if rise > 0 else float("inf"),
                    "of_stationary": value * (1.0 - discount) / reward if reward > 0 else float("nan")})
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path, help="run folders (metrics.jsonl, config.yaml)")
    p.add_argument("--every", type=_positive, default=8000, help="env steps per stretch")
    args = p.parse_args(argv)
    from sd.agent import rundir

    try:
        for run in args.runs:
            if not (run / rundir.METRICS).is_file():
                raise UserError(f"{run}: no {rundir.METRICS} (a run folder of sd train has one)")
            # live: a run still training may have a half-written last line
            rows = rundir.read_jsonl(run / rundir.METRICS, live=True, need=("step",))
            print(f"{run} (discount {discount_of(run):.4f})")
            print("  env steps       updates  value  target   gap  rise/update  updates per gap  of stationary")
            for s in stretches(rows, args.every, discount_of(run)):
                print(f"  {s['steps'][0]:>6}-{s['steps'][1]:<7} {s['updates']:>7.0f} {s['value']:6.2f} "
                      f"{s['target']:7.2f} {s['gap']:5.2f} {s['rise']:12.4f} {s['updates_per_gap']:16.0f} "
                      f"{s['of_stationary']:14.2f}")
    except (UserError, rundir.RunLogError) as exc:
        print(f"critic_lag: error: {exc}", file=sys.stderr)
        return 2
    return 0


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive number of env steps, not {value}")
    return value


if __name__ == "__main__":
    sys.exit(main())
