# Snakemake script of the figure_<name> rules: see analysis.pipeline.make_figure.
import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir).resolve().parents[1]))  # the repo (analysis/)

with open(snakemake.log[0], "w") as log:
    sys.stderr = sys.stdout = log
    from analysis.pipeline import make_figure

    make_figure({k: v for k, v in snakemake.params.items()}, snakemake.output.png[: -len(".png")])
