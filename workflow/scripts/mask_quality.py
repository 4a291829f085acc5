# Snakemake script of the mask_quality rule: see analysis.pipeline.make_mask_quality.
import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir).resolve().parents[1]))  # the repo (analysis/)

with open(snakemake.log[0], "w") as log:
    sys.stderr = sys.stdout = log
    from analysis.pipeline import make_mask_quality

    make_mask_quality(list(snakemake.input), {k: v for k, v in snakemake.output.items()},
                      profile=snakemake.params.profile)
