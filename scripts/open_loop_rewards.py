"""Is the world model wrong about the states the policy now visits, or only about the actions
it imagines? A test of model exploitation from a run's checkpoint and replay, no env needed.

For windows of real episodes from the replay (the newest ones, and optionally an earlier
stretch for contrast), the world model filters `--context` real steps, then predicts
`--horizon` steps ahead from that posterior state in three ways:
  teacher-forced  the reward head on the posterior of the real frames (what the reward loss sees);
  open loop       the prior rolled forward with the *real* actions, no frames (how well the
                  model predicts the real future of these states);
  imagined        the prior rolled forward with the *current policy's* sampled actions (what
                  the actor is trained on: the imagined reward of DreamerV3's rollouts).
Printed per stretch: the mean reward per agent step of each beside the real one. A model
that predicts the real future well (open loop ~ real) but imagines far more reward for the
policy's own actions is being exploited; one that is already wrong in open loop does not
know these states (too little capacity or data for them).

And the critic's calibration on the same stretch's whole episodes: its mean value on the
filtered real states beside the discounted return the episode actually got from each state,
continued past the time limit (not a terminal) with the critic's value at the last state
(a lower bound when the critic under-estimates) or with the episode's mean reward per step
(critic-free). The critic values the current policy: compare it on the newest episodes.
The replay is read, never changed (a run may still be training on it).

    python scripts/open_loop_rewards.py --run results/learn-check/runs/dmc-cheetah-run/dreamer-star/seed0 \\
        --compare-at 64000
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sd.errors import UserError  # noqa: E402


def load_run(folder: Path, device: str = "cpu"):
    """The agent, replay and config of a run folder's resume checkpoint (ckpt/latest.pt)."""
    from sd.agent import rundir
    from sd.agent.agent import Agent
    from sd.agent.checkpoint import load_checkpoint
    from sd.agent.config import config_from_values
    from sd.agent.replay import Replay
    from sd.methods import load_method

    path = folder / rundir.CKPT_DIR / rundir.LATEST_CKPT
    if not path.is_file():
        raise UserError(f"{folder}: no ckpt/latest.pt (a run with `keep_checkpoint: true`, or one "
                        f"still training, has one)")
    ckpt = load_checkpoint(path)
    cfg = config_from_values(ckpt["config"], ckpt["config"]["size"])
    spec = load_method(cfg.method)
    replay = Replay(cfg.replay_capacity, cfg.replay_chunk, folder / rundir.CKPT_DIR / "replay", cfg.seed)
    try:   # read-only: a run still training has chunk files past its checkpoint; keep them
        replay.load_state_dict(ckpt["replay"], prune=False)
    except (OSError, ValueError, KeyError) as exc:
        raise UserError(f"cannot read the replay in {folder / 'ckpt' / 'replay'} ({exc})") from None
    action_dim = int(replay.latest(1)["action"].shape[-1])
    agent = Agent(cfg.agent, spec, action_dim, device, cfg.seed)
    agent.load_state_dict(ckpt["agent"]["modules"])   # the networks only (no optimiser, no RNG)
    agent.eval()
    return agent, replay, cfg, ckpt["counters"]


def replay_index_at(replay, decisions: int, action_repeat: int, env_step: int) -> int:
    """The absolute replay index just past the transitions of the first `env_step` env steps
    (and past an episode's final transition that ends exactly there). Every transition but
    an episode's last one (`is_last`, no action) is one agent step, and the checkpoint's
    `decisions` counts the agent steps up to `replay.count`."""
    import numpy as np

    last = replay.gather(np.arange(replay.start, replay.count), ["is_last"])["is_last"].astype(bool)
    acted_from = np.cumsum((~last)[::-1])[::-1]        # agent steps in [i, count), i = idx
    steps_before = decisions - acted_from               # agent steps before transition i
    hits = np.flatnonzero(steps_before * action_repeat >= env_step)
    if not len(hits):
        return replay.count
    i = int(hits[0])
    if i < len(last) and last[i]:
        i += 1                                          # the episode ending there, included
    return replay.start + i


def windows(replay, end: int, count: int, length: int) -> dict:
    """`count` consecutive, non-overlapping windows of `length` transitions ending at absolute
    index `end` (exclusive), as (count, length, ...) arrays, each window within one episode
    where possible (windows that cross an episode start are dropped)."""
    import numpy as np

    starts = [end - (i + 1) * length for i in range(count)]
    starts = [s for s in starts if s >= replay.start]
    out: dict[str, list] = {}
    for s in starts:
        win = replay.gather(np.arange(s, s + length))
        if win["is_first"][1:].any():
            continue
        win["is_first"][0] = True
        for key, value in win.items():
            out.setdefault(key, []).append(value)
    if not out:
        raise UserError(f"no whole window of {length} steps before index {end} in the replay")
    return {key: np.stack(value) for key, value in out.items()}


def whole_episodes(replay, end: int, count: int) -> list[dict]:
    """Up to `count` whole episodes (is_first ... is_last) ending before absolute index `end`,
    newest first, each as (L, ...) arrays."""
    import numpy as np

    lo = replay.start
    first = replay.gather(np.arange(lo, end), ["is_first"])["is_first"]
    bounds = np.append(lo + np.flatnonzero(first), end)
    out = []
    for a, b in zip(bounds[::-1][1:], bounds[::-1][:-1]):      # (start, next start), newest first
        ep = replay.gather(np.arange(a, b))
        if ep["is_last"][-1]:
            out.append(ep)
        if len(out) == count:
            break
    return out


def discounted_to_go(rewards, bootstrap: float, discount: float):
    """G_t = r_{t+1} + discount * G_{t+1} for t < L-1, with G_{L-1} = bootstrap: (L-1,).
    The agent's own lambda_returns at lambda 1 (only the bootstrap value enters)."""
    import torch

    from sd.agent.maths import lambda_returns

    reward = torch.as_tensor(rewards[1:], dtype=torch.float64)[:, None]     # (L-1, 1)
    value = torch.zeros(len(rewards), 1, dtype=torch.float64)
    value[-1] = bootstrap
    return lambda_returns(reward, value, torch.full_like(reward, discount), 1.0)[:, 0].numpy()


def critic_calibration(agent, episodes: list[dict], discount: float, seed: int = 0) -> dict:
    """The critic's mean value on the filtered states of whole episodes beside the discounted
    return each state actually got, continued past the time limit (not a terminal) two
    ways: with the critic's own value at the last state (`return_to_go_critic`: a lower
    bound on the truth when the critic under-estimates, since about half of each return is
    that bootstrap at discount 0.997 and 500-step episodes), and as if the episode's mean
    reward per step went on for ever (`return_to_go_stationary`: independent of the critic)."""
    import numpy as np
    import torch

    from sd.agent.agent import to_torch
    from sd.agent.maths import TwoHot
    from sd.agent.world_model import autocast

    wm, gen = agent.wm, torch.Generator().manual_seed(seed)
    values, by_critic, stationary = [], [], []
    with torch.no_grad(), autocast(agent.cfg, torch.device(agent.device)):
        for ep in episodes:
            b = to_torch({k: v[None] for k, v in ep.items()}, agent.device)
            h, z, _, _ = wm.rssm.observe(wm.embed(b), b["action"], b["is_first"], gen)
            v = TwoHot(agent.ac.critic(torch.cat([h, z], -1)).float(), wm.bins).mean()[0].numpy()  # (L,)
            r = ep["reward"].astype(np.float64)                                                   # (L,)
            alive = 0.0 if ep["is_terminal"][-1] else 1.0
            values.append(v[:-1])
            by_critic.append(discounted_to_go(r, alive * float(v[-1]), discount))
            mean_reward = r[1:].mean()
            stationary.append(discounted_to_go(r, alive * mean_reward / (1 - discount), discount))
    return {"critic_value": float(np.concatenate(values).mean()),
            "return_to_go_critic": float(np.concatenate(by_critic).mean()),
            "return_to_go_stationary": float(np.concatenate(stationary).mean())}


def predict(agent, batch: dict, context: int, horizon: int, seed: int = 0) -> dict:
    """Mean reward per step over the `horizon` steps after `context` filtered ones: real,
    teacher-forced, open loop (real actions) and imagined (policy actions)."""
    import torch

    from sd.agent.agent import to_torch
    from sd.agent.maths import TwoHot

    from sd.agent.world_model import autocast

    wm, bins = agent.wm, agent.wm.bins
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad(), autocast(agent.cfg, torch.device(agent.device)):
        b = to_torch(batch, agent.device)
        embed = wm.embed(b)                                                    # (N, T, E)
        h, z, _, _ = wm.rssm.observe(embed, b["action"], b["is_first"], gen)   # (N, T, D), (N, T, S*C)
        feat = torch.cat([h, z], -1)
        tf = TwoHot(wm.reward_head(feat).float(), bins).mean()                 # (N, T)
        c = context - 1                                                        # the start state
        real = b["reward"][:, c + 1: c + 1 + horizon]                           # (N, H)
        results = {"real": real.mean().item(), "teacher_forced": tf[:, c + 1: c + 1 + horizon].mean().item()}
        given = {"open_loop": b["action"][:, c: c + horizon].transpose(0, 1),  # (H, N, A): taken at c + k
                 "imagined": None}                                          # the policy's samples
        for name, actions in given.items():
            feats, _, _ = agent.ac.imagine(wm, h[:, c], z[:, c], gen, horizon, actions)  # (H+1, N, F)
            results[name] = TwoHot(wm.reward_head(feats[1:]).float(), bins).mean().mean().item()
    return results


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", required=True, type=Path, help="a run folder with ckpt/latest.pt")
    p.add_argument("--windows", type=int, default=64, help="windows per stretch (default 64)")
    p.add_argument("--context", type=int, default=16, help="filtered real steps before predicting")
    p.add_argument("--horizon", type=int, default=15, help="steps predicted (DreamerV3 imagines 15)")
    p.add_argument("--compare-at", type=int, action="append", default=[], metavar="ENV_STEP",
                   help="also the stretch of replay ending at this env step (repeatable)")
    p.add_argument("--episodes", type=int, default=4,
                   help="whole episodes per stretch for the critic's calibration (0: skip)")
    p.add_argument("--json", type=Path, help="write the table as JSON too")
    args = p.parse_args(argv)
    try:
        if args.context < 1 or args.horizon < 1 or args.windows < 1 or args.episodes < 0:
            raise UserError("--context, --horizon and --windows must be >= 1, --episodes >= 0")
        from sd.runtime import configure_process
        configure_process()
        agent, replay, cfg, counters = load_run(args.run)
        step = int(counters["step"])
        length = args.context + args.horizon
        ends = [("newest", replay.count)]
        for env_step in args.compare_at:
            index = replay_index_at(replay, int(counters["decisions"]), cfg.action_repeat, env_step)
            if not (0 < env_step <= step and index >= replay.start + length):
                raise UserError(f"--compare-at {env_step}: outside the replay (env steps up to "
                                f"{step}, at least {length} transitions in)")
            ends.append((f"to {env_step}", index))
        rows = []
        for label, end in ends:
            batch = windows(replay, end, args.windows, length)
            r = predict(agent, batch, args.context, args.horizon, cfg.seed)
            episodes = whole_episodes(replay, end, args.episodes) if args.episodes else []
            if episodes:
                r.update(critic_calibration(agent, episodes, cfg.agent.discount, cfg.seed))
            rows.append({"stretch": label, "windows": len(batch["reward"]), **r})
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{args.run}: checkpoint at env step {step}; mean reward per agent step over "
          f"{args.horizon} steps after {args.context} filtered ones")
    print(f"{'replay stretch':<16}{'windows':>8}{'real':>9}{'teacher-forced':>16}{'open loop':>11}"
          f"{'imagined':>10}{'critic value':>14}{'to-go (critic)':>16}{'to-go (stat.)':>15}")
    for r in rows:
        calib = (f"{r['critic_value']:>14.3f}{r['return_to_go_critic']:>16.3f}{r['return_to_go_stationary']:>15.3f}"
                 if "critic_value" in r else "   (no whole episode in this stretch)")
        print(f"{r['stretch']:<16}{r['windows']:>8}{r['real']:>9.4f}{r['teacher_forced']:>16.4f}"
              f"{r['open_loop']:>11.4f}{r['imagined']:>10.4f}{calib}")
    if args.json:
        from sd.atomic import atomic_write_json
        atomic_write_json(args.json, {"run": str(args.run), "checkpoint_step": step,
                                      "context": args.context, "horizon": args.horizon, "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
