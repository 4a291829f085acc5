# Snakemake script of the table_<name> rules: see analysis.pipeline.make_table.
import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir).resolve().parents[1]))  # the repo (analysis/)

with open(snakemake.log[0], "w") as log:
    sys.stderr = sys.stdout = log
    from analysis.pipeline import make_table

    make_table({k: v for k, v in snakemake.params.items()}, {k: v for k, v in snakemake.output.items()})
