# Segmentation Dreamer: the paper's tables and figures from runs this workflow schedules.
#
#   snakemake -j2 tables                         # default study: configs/study/quick.yaml
#   snakemake -j2 figures --config profile=smoke
#   snakemake -j2 results/figures/dmc-curves.png # one figure and only the runs it needs
#   snakemake -j2 all --config profile=paper     # everything (better: --profile profiles/slurm)
#   snakemake -j2 all --report results/report.html --report-after-run   # (`make report`)
#                                                # everything, then the HTML report of it
#   snakemake --report results/report.html tables  # report of what `tables` made
#
# The study (which tasks x methods x seeds, budgets, tables, figures) is a profile under
# configs/study/, validated against workflow/schemas/study.schema.yaml. Rules live in
# workflow/rules/; baselines listed in the study's `baselines:` bring their own rules from
# baselines/<name>/rules.smk (see baselines/README.md).
import os
import sys
from pathlib import Path

from snakemake.utils import min_version

from analysis import paths
from sd.agent import rundir
from analysis.study import FIT_MODELS, load_study
from sd.errors import UserError

min_version("9.0")

try:
    # this workflow's own baselines/ (a copy of it reads its copy's folders)
    study = load_study(config, baselines_dir=Path(workflow.basedir) / "baselines")
except UserError as exc:
    # One line, no traceback: the message names the bad value and the valid ones.
    sys.exit(f"study config error: {exc}")

# The study's background videos must be there before any job starts (each job would fail
# on its own otherwise); relative to the working directory, as every job resolves it.
if study.config.get("videos"):
    from sd.envs.video_sources import require_folder
    try:
        require_folder(study.config["videos"])
    except UserError as exc:
        sys.exit(f"study config error: {exc}")

# PerSAM needs SAM weights (`sd masks fit --help`); say so before hours of other jobs run.
if any(fit[1] == "persam" for fit in study.mask_fits()) and not (
    study.config["masks"]["weights"].get("persam") or os.environ.get("SD_SAM_WEIGHTS")
):
    print(
        "warning: persam-1 runs need SAM weights: set masks.weights.persam in the study "
        "(or $SD_SAM_WEIGHTS), or have facebook/sam-vit-base in the Hugging Face cache; "
        "without any of them their fit_mask_model jobs fail",
        file=sys.stderr,
    )

# Jobs run this interpreter's `sd` (the .venv need not be activated).
PYTHON = sys.executable
RESULTS = study.results

report: "workflow/report/workflow.rst"


include: "workflow/rules/common.smk"
include: "workflow/rules/masks.smk"
include: "workflow/rules/train.smk"
include: "workflow/rules/analysis.smk"

for _baseline in study.baselines:

    include: f"baselines/{_baseline}/rules.smk"

    # A folder that breaks the contract (no rule baseline_NAME making the run's `done`)
    # stops here with one line, before a plan that would quietly leave its runs out.
    check_baseline_rule(_baseline)


rule all:
    default_target: True
    input:
        rules.tables.input,
        rules.figures.input,
