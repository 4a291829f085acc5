# Snakemake script of the aggregate rule: see analysis.pipeline.make_aggregate.
import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir).resolve().parents[1]))  # the repo (analysis/)

with open(snakemake.log[0], "w") as log:
    sys.stderr = sys.stdout = log
    from analysis.pipeline import make_aggregate

    make_aggregate(snakemake.params.runs, snakemake.params.analysis, {k: v for k, v in snakemake.output.items()})
