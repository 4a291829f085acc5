"""Analysis side of the Segmentation Dreamer pipeline.

    paths      run / mask-model directory layout (the task-name <-> path mapping)
    study      study configs (configs/study/*.yaml): load, validate, expand into runs
    aggregate  run directories -> tidy pandas tables (evaluations, episodes, metrics)
    stats      "final" performance, mean +- SEM, IQM with stratified-bootstrap CIs
    tables     Markdown / LaTeX / CSV / HTML tables of final performance
    figures    the paper's figures (seaborn; PNG + PDF)
    mask_quality  the table of mask sources vs ground truth (from `sd masks eval`)
    pipeline   what the Snakemake rules run (workflow/scripts/ are thin wrappers)
    labels     display names of tasks and methods
    reference  published numbers: the paper's reported ones (docs/design.md §8), and the
               learning curves of reference_curves/ (official DreamerV3 and TD-MPC2 on
               DMC) that curves figures draw beside ours (`reference: dreamerv3`)

File writes go through sd.atomic (torch-free; every output mode 0644).

Nothing here imports torch or the simulators (study.py asks sd.methods about method names,
which does), so tables and figures run anywhere pandas does.
"""
