# Workflow profile Snakemake picks up by itself (it looks for profiles/default/ beside
# the Snakefile); command-line flags win. Local runs on a laptop or CI machine.
# A run interrupted half-way leaves no `done`, so Snakemake reruns it (and `sd train`
# resumes from its checkpoint); other half-written outputs are rerun, not kept.
rerun-incomplete: true
# Show a failing job's log (the tqdm progress of `sd train` lives there).
show-failed-logs: true
printshellcmds: false
# What reruns a finished job: newer or changed inputs, changed params (a training rule's
# run.yaml: a changed budget) and a changed software stack -- not `code`: an update of the
# suite that edits a rule's command would otherwise rerun, i.e. start over, every finished
# training run (Snakemake deletes a job's outputs before running it).
rerun-triggers: [mtime, params, input, software-env]
