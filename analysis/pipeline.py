"""What the Snakemake rules run (workflow/scripts/*.py are thin wrappers around these),
as plain functions of plain data so the tests call them without Snakemake.

`params` is the dict the rule passes (see workflow/rules/analysis.smk `analysis_params`):
runs (records: task, method, seed, dir), spec (the table/figure entry of the study, read
back here as analysis.settings.TableSettings / FigureSettings), name (its key), methods,
tasks, profile, description, budget (lines), steps ({method: its runs' step budget}),
analysis (AnalysisSettings: final_fraction, bootstrap_reps, confidence, seed).
"""
from __future__ import annotations

from analysis import labels, stats, tables
from sd import atomic
from analysis.aggregate import load_runs, training_iou
from analysis.settings import AnalysisSettings, FigureSettings, TableSettings
from sd.errors import UserError


def make_aggregate(records, analysis: dict, out: dict) -> None:
    """out: evals, episodes, metrics, runs -> CSV paths (one tidy table each)."""
    data = load_runs(records)
    finals = stats.final_scores(data.evals, AnalysisSettings.from_dict(analysis).final_fraction)
    runs = finals.merge(training_iou(data), on=["task", "method", "seed"], how="left")
    runs = runs.rename(columns={"iou": "train_iou"})
    for name, frame in (("evals", data.evals), ("episodes", data.episodes),
                        ("metrics", data.metrics), ("runs", runs)):
        atomic.atomic_write_csv(out[name], frame)


def make_table(params: dict, out: dict):
    """out: md, tex, csv, html -> paths. The table's `kind` (default final) picks what."""
    spec = TableSettings.from_dict(params.get("name", "table"), params["spec"])
    if spec.kind == "peer-check":
        return make_peer_check(params, out)
    analysis = AnalysisSettings.from_dict(params["analysis"])
    pretrained = tuple(params.get("pretrained", ()))
    data = load_runs(params["runs"])
    finals = stats.final_scores(data.evals, analysis.final_fraction, stats.SCORES[spec.score])
    if spec.score != "return" and finals["final"].isna().all() and len(finals):
        raise UserError(f"table {spec.title!r}: score {spec.score!r}, but none of its runs logs a "
                        f"{stats.SCORES[spec.score]} (only Meta-World's envs report success)")
    summary = stats.summarize(finals, reps=analysis.bootstrap_reps,
                              confidence=analysis.confidence, seed=analysis.seed)
    notes = tables.standard_notes(
        fraction=analysis.final_fraction, profile=params["profile"],
        description=params["description"], budget=params["budget"],
        n_seeds=summary["n_seeds"].tolist() or [0], score=spec.score)
    if note := labels.offline_note(params["methods"], pretrained):
        notes.append(note)
    table = tables.build_table(summary, title=spec.title, methods=params["methods"],
                               tasks=params["tasks"], reference_columns=spec.reference,
                               notes=notes, pretrained=pretrained, finals=finals,
                               reference_mask=spec.reference_mask, score=spec.score)
    _write_formats(out, md=tables.to_markdown(table), tex=tables.to_latex(table),
                   html=tables.to_html(table), csv=tables.to_frame(table))
    return table


def _write_formats(out: dict, *, csv, **texts: str) -> None:
    """Every format rendered first, then each written (atomically): a rendering error
    leaves none of them half-made."""
    for name, text in texts.items():
        atomic.atomic_write_text(out[name], text)
    atomic.atomic_write_csv(out["csv"], csv)


def make_peer_check(params: dict, out: dict):
    """A `kind: peer-check` table (analysis.peer_check): methods are [ours, peer]."""
    from analysis import peer_check

    spec = TableSettings.from_dict(params.get("name", "table"), params["spec"])
    ours, peer = params["methods"]
    after = spec.after if spec.after is not None else peer_check.DEFAULT_AFTER
    budget = params.get("steps", {}).get(ours)          # the study's steps of our runs
    data = load_runs(params["runs"])
    rows = peer_check.compare(data.evals, ours, peer, params["tasks"], after, budget=budget,
                              metrics=data.metrics)
    notes = peer_check.notes(params["runs"], ours, peer, after, budget,
                             f"Budget (study profile {params['profile']}): " + "; ".join(params["budget"]) + ".",
                             params["description"])
    kw = dict(title=spec.title, ours=ours, peer=peer, tasks=params["tasks"], notes=notes)
    _write_formats(out, md=peer_check.to_markdown(rows, **kw), tex=peer_check.to_latex(rows, **kw),
                   html=peer_check.to_html(rows, **kw), csv=rows)
    print(peer_check.summary(rows, params["tasks"]))
    return rows


def make_figure(params: dict, out_stem: str):
    """Writes out_stem.png and out_stem.pdf."""
    from analysis import figures

    spec = FigureSettings.from_dict(params.get("name", "figure"), params["spec"])
    pretrained = tuple(params.get("pretrained", ()))
    data = load_runs(params["runs"])
    fig_spec = figures.FigureSpec(
        kind=spec.kind, title=spec.title or params.get("name", spec.kind),
        methods=params["methods"], tasks=params["tasks"],
        final_fraction=AnalysisSettings.from_dict(params["analysis"]).final_fraction,
        footnote=" ".join(filter(None, [f"study profile {params['profile']}: " + "; ".join(params["budget"]),
                                        labels.offline_note(params["methods"], pretrained)])),
        run_dirs={(r["task"], r["method"], r["seed"]): r["dir"] for r in params["runs"]},
        reference=spec.reference, pretrained=pretrained, score=spec.score)
    return figures.render(data, fig_spec, out_stem)


def make_mask_quality(csv_paths, out: dict, *, profile: str) -> None:
    """out: md, csv, html -> paths."""
    from analysis import mask_quality

    mask_quality.write(mask_quality.load(csv_paths), out, profile=profile)
