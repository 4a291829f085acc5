# Aggregation, tables and figures. Each table and figure of the study is its own rule
# (table_<name>, figure_<name>) whose inputs are only the runs it shows, so
# `snakemake -j2 results/figures/<name>.png` trains and draws just that.

TABLE_EXTS = (".md", ".tex", ".csv", ".html")
FIGURE_EXTS = (".png", ".pdf")


def rule_name(prefix, name):
    return prefix + "_" + name.replace("-", "_")


def analysis_params(spec, runs):
    """What the analysis scripts need: the runs, the output's settings (a TableSettings or
    FigureSettings, as the plain dict of the study file) and the study context."""
    return {
        "runs": [r.record() for r in runs],
        "spec": spec.as_params(),
        "profile": study.profile,
        "description": study.config["description"],
        "budget": study.budget_lines(spec.experiments),
        "analysis": study.analysis.as_params(),
        # mask models given pretrained weights; the others' labels say "(offline)"
        "pretrained": sorted(m for m, w in study.config["masks"]["weights"].items() if w),
        # each method's step budget in this output (the peer check compares up to it)
        "steps": {m: max(r.settings.steps for r in runs if r.method == m) for m in sorted({r.method for r in runs})},
        "methods": study.output_methods(spec),
        "tasks": study.output_tasks(spec),
    }


rule aggregate:
    input:
        [r.done for r in study.runs.values()],
    output:
        evals=RESULTS + "/aggregate/evals.csv",
        episodes=RESULTS + "/aggregate/episodes.csv",
        metrics=RESULTS + "/aggregate/metrics.csv",
        runs=report(
            RESULTS + "/aggregate/runs.csv",
            caption="../report/aggregate.rst",
            category="Data",
        ),
    log:
        RESULTS + "/logs/analysis/aggregate.log",
    params:
        runs=[r.record() for r in study.runs.values()],
        analysis=study.analysis.as_params(),
    script:
        "../scripts/aggregate.py"


for _name, _spec in study.tables.items():
    _runs = study.output_runs(_spec)

    rule:
        name:
            rule_name("table", _name)
        input:
            [r.done for r in _runs],
        output:
            md=f"{RESULTS}/tables/{_name}.md",
            tex=f"{RESULTS}/tables/{_name}.tex",
            csv=f"{RESULTS}/tables/{_name}.csv",
            html=report(
                f"{RESULTS}/tables/{_name}.html",
                caption="../report/output.rst",
                category="Tables",
                labels={"table": _name},
            ),
        log:
            f"{RESULTS}/logs/analysis/table-{_name}.log",
        params:
            **analysis_params(_spec, _runs),
            name=_name,
        script:
            "../scripts/table.py"


for _name, _spec in study.figures.items():
    _runs = study.output_runs(_spec)

    rule:
        name:
            rule_name("figure", _name)
        input:
            [r.done for r in _runs],
        output:
            png=report(
                f"{RESULTS}/figures/{_name}.png",
                caption="../report/output.rst",
                category="Figures",
                labels={"figure": _name, "kind": _spec.kind},
            ),
            pdf=f"{RESULTS}/figures/{_name}.pdf",
        log:
            f"{RESULTS}/logs/analysis/figure-{_name}.log",
        params:
            **analysis_params(_spec, _runs),
            name=_name,
        script:
            "../scripts/figure.py"


MASK_EVALS = [study.mask_eval_csv(*source) for source in study.mask_sources()]

# (only when the study has mask sources: everything marked for the report must exist)
if MASK_EVALS:

    rule mask_quality:
        input:
            MASK_EVALS,
        output:
            md=RESULTS + "/tables/mask-quality.md",
            csv=RESULTS + "/tables/mask-quality.csv",
            html=report(
                RESULTS + "/tables/mask-quality.html",
                caption="../report/mask_quality.rst",
                category="Tables",
                labels={"table": "mask-quality"},
            ),
        log:
            RESULTS + "/logs/analysis/mask-quality.log",
        params:
            profile=study.profile,
        script:
            "../scripts/mask_quality.py"


rule tables:
    input:
        rules.aggregate.output,
        [f"{RESULTS}/tables/{n}{ext}" for n in study.tables for ext in TABLE_EXTS],
        rules.mask_quality.output if MASK_EVALS else [],


rule figures:
    input:
        [f"{RESULTS}/figures/{n}{ext}" for n in study.figures for ext in FIGURE_EXTS],


# A table or figure this study does not make (a misspelt name, or another profile's
# output): stop with one line naming what it does make, instead of Snakemake's bare "No
# rule to produce". Its output pattern leaves out every real output above, so it never
# competes with their rules.
_OUTPUTS = [f"{RESULTS}/tables/{n}{ext}" for n in study.tables for ext in TABLE_EXTS]
_OUTPUTS += [f"{RESULTS}/figures/{n}{ext}" for n in study.figures for ext in FIGURE_EXTS]
_OUTPUTS += [f"{RESULTS}/tables/mask-quality{ext}" for ext in (".md", ".csv", ".html")] if MASK_EVALS else []


def unknown_output_error(wildcards):
    import glob
    from pathlib import Path

    import yaml

    path = wildcards.unknown_output
    if os.path.isabs(path):           # rules match paths relative to the working directory
        rel = os.path.relpath(path)
        stop_with(f"{path}: an absolute path; this workflow's outputs are named relative to "
                  f"the working directory {os.getcwd()}" + ("" if rel.startswith("..") else f": ask for {rel}"))
    owners = []                       # the profiles whose results folder holds the path
    for f in sorted(glob.glob(os.path.join(workflow.basedir, "configs", "study", "*.yaml"))):
        root = str((yaml.safe_load(Path(f).read_text()) or {}).get("results") or "results")
        if root != RESULTS and len(root) > len(RESULTS) and path.startswith(root + "/"):
            owners.append(os.path.basename(f)[:-5])
    if owners:
        stop_with(f"{path}: an output of another study profile (this one is {study.profile!r}, "
                  f"results in {RESULTS}/); add " + " or ".join(f"--config profile={o}" for o in owners))
    if not path.startswith(RESULTS + "/"):
        stop_with(f"{path}: not under this study's results folder {RESULTS}/ (profile "
                  f"{study.profile!r}); another profile's outputs need --config profile=NAME")
    made: dict = {}
    for p in _OUTPUTS:
        stem, ext = os.path.splitext(os.path.relpath(p, RESULTS))
        made.setdefault(stem, []).append(ext[1:])
    names = [f"{stem}.{{{','.join(exts)}}}" for stem, exts in sorted(made.items())]
    stop_with(f"{path}: not an output of study profile {study.profile!r}; valid: {', '.join(names)}")


rule unknown_output:
    input:
        unknown_output_error,
    output:
        "{unknown_output}",
    wildcard_constraints:
        unknown_output="(?!(?:" + "|".join(re.escape(p) for p in _OUTPUTS) + ")$)"
        r"(?:.+/)?(?:tables|figures)/[^/]+\.(?:md|tex|csv|html|png|pdf)",
