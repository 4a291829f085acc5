#!/usr/bin/env python3
"""Fetch Kinetics-400 "driving car" clips as distraction videos, laid out for sd.envs:

    OUT/train/<youtube_id>.mp4   from the Kinetics-400 training annotations (paper: 100)
    OUT/test/<youtube_id>.mp4    from the validation annotations (held-out test videos)

then use them with `sd.envs.make(..., videos="OUT")` or `--videos OUT` on the CLI.

Needs the Kinetics-400 annotation CSVs (columns label,youtube_id,time_start,time_end,...;
see scripts/fetch_kinetics.md for where to get them), and, to download, `yt-dlp` and
`ffmpeg` on PATH (not project dependencies). Clips are cut to their annotated 10 s and
scaled to a 256-pixel short side (sd.envs decodes them down to 64x64 anyway).
YouTube removes videos over time, so expect some of the ids to fail: the script keeps
drawing (in a fixed, seeded order) until it has the requested number or runs out.

    python scripts/fetch_kinetics.py --train-csv kinetics400/train.csv \\
        --val-csv kinetics400/validate.csv --out data/kinetics-driving-car --dry-run
"""
from __future__ import annotations

import argparse
import csv
import os
import random
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

LABEL = "driving car"


def clips_of(csv_path: Path, label: str) -> list[tuple[str, float, float]]:
    """(youtube_id, start, end) of the rows with this label, sorted by id."""
    with open(csv_path, newline="") as f:
        rows = [(r["youtube_id"], float(r["time_start"]), float(r["time_end"]))
                for r in csv.DictReader(f) if r["label"].strip().strip('"') == label]
    if not rows:
        sys.exit(f"no rows with label {label!r} in {csv_path}")
    return sorted(rows)


def download(youtube_id: str, start: float, end: float, out: Path) -> bool:
    """Cut [start, end] of the video into `out` (mp4, 256-pixel short side)."""
    with tempfile.TemporaryDirectory() as tmp:
        fetch = ["yt-dlp", "-q", "--no-warnings", "-f", "bv*[height<=480]/b[height<=480]/b",
                 "--download-sections", f"*{start}-{end}", "-o", str(Path(tmp) / "raw.%(ext)s"),
                 f"https://www.youtube.com/watch?v={youtube_id}"]
        got = list(Path(tmp).glob("raw.*")) if subprocess.run(fetch).returncode == 0 else []
        if not got:
            return False
        raw = got[0]
        part = out.with_suffix(".part.mp4")
        scale = ["ffmpeg", "-loglevel", "error", "-y", "-i", str(raw), "-an",
                 "-vf", "scale='if(gt(iw,ih),-2,256)':'if(gt(iw,ih),256,-2)'",
                 "-c:v", "libx264", "-crf", "23", str(part)]
        if subprocess.run(scale).returncode != 0:
            part.unlink(missing_ok=True)
            return False
        os.replace(part, out)                     # atomic: no half-written clips
    return True


def fetch_split(clips, count: int, folder: Path, seed: int, dry_run: bool) -> int:
    order = list(clips)
    random.Random(seed).shuffle(order)
    if not dry_run:
        folder.mkdir(parents=True, exist_ok=True)
    have = 0
    for youtube_id, start, end in order:
        if have >= count:
            break
        out = folder / f"{youtube_id}.mp4"
        if dry_run:
            print(f"would fetch {youtube_id} [{start:g}, {end:g}] -> {out}")
            have += 1
        elif out.exists() or download(youtube_id, start, end, out):
            have += 1
            print(f"[{have}/{count}] {out}", flush=True)
        else:
            print(f"skipped {youtube_id} (unavailable)", file=sys.stderr)
    return have


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train-csv", type=Path, required=True)
    parser.add_argument("--val-csv", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--train", type=int, default=100, help="training videos (paper: 100)")
    parser.add_argument("--test", type=int, default=30, help="held-out test videos")
    parser.add_argument("--label", default=LABEL)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--dry-run", action="store_true", help="print the plan only")
    args = parser.parse_args()
    if not args.dry_run:
        missing = [tool for tool in ("yt-dlp", "ffmpeg") if shutil.which(tool) is None]
        if missing:
            sys.exit(f"missing tools on PATH: {', '.join(missing)} "
                     f"(e.g. pip install yt-dlp; apt-get install ffmpeg)")
    train = fetch_split(clips_of(args.train_csv, args.label), args.train, args.out / "train",
                        args.seed, args.dry_run)
    test = fetch_split(clips_of(args.val_csv, args.label), args.test, args.out / "test",
                       args.seed, args.dry_run)
    print(f"{train} train and {test} test videos under {args.out}")
    return 0 if train and test else 1


if __name__ == "__main__":
    sys.exit(main())
