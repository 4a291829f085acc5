"""Study configs: load a profile, validate it, expand it into runs.

A study (configs/study/<profile>.yaml, schema workflow/schemas/study.schema.yaml) names
experiments (tasks x methods x seeds with a budget), tables and figures. The Snakefile
calls `load_study(config)`; everything it schedules comes from the returned `Study`.

Which profile: `--config profile=NAME` (default `quick`). Any other top-level key given
with `--config KEY=VALUE` or `--configfile FILE` replaces the profile's key (shallow:
`--config seeds=[0]` replaces the seed list; `run` would be replaced as a whole).

Every problem is a `sd.errors.UserError` with one line that names the bad value and the
valid ones (the Snakefile prints it and stops before building the DAG).
"""
from __future__ import annotations

import copy
import functools
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from analysis import paths
from analysis.settings import AnalysisSettings, FigureSettings, RunSettings, TableSettings
from sd.agent import rundir
from sd.baselines import BASELINES_DIR, META_FILE, baseline_names, method_owners
from sd.errors import UserError, unknown
from sd.masks.base import FITTED_KINDS, MaskSpec, parse_spec

REPO = Path(__file__).resolve().parent.parent
PROFILES_DIR = REPO / "configs" / "study"
SCHEMA = REPO / "workflow" / "schemas" / "study.schema.yaml"
DEFAULT_PROFILE = "quick"
# Mask models `sd masks fit --model` knows (the MODEL of a MODEL-N spec).
FIT_MODELS = FITTED_KINDS
# Snakemake's own config keys that are not part of a study.
_NOT_STUDY = {"profile"}


@dataclass(frozen=True)
class StudyRun:
    """One training run the study plans: (task, method, seed) with its settings (the run
    itself, built and trained, is sd.agent.run.Run)."""
    task: str
    method: str
    seed: int
    settings: RunSettings = field(hash=False, compare=False)   # its budget
    experiments: tuple = field(default=(), hash=False, compare=False)
    baseline: bool = False
    mask: MaskSpec | None = None                           # the @SPEC, if any
    mask_seed: int | None = None                           # seed of the fitted mask model
    results: str = paths.RESULTS                           # the study's results root

    @property
    def key(self) -> tuple[str, str, int]:
        return self.task, self.method, self.seed

    @property
    def dir(self) -> str:
        return paths.run_dir(self.task, self.method, self.seed, self.results)

    @property
    def done(self) -> str:
        return f"{self.dir}/{rundir.DONE}"

    @property
    def mask_model_dir(self) -> str | None:
        if self.mask is None or self.mask.kind not in FITTED_KINDS:
            return None
        return paths.mask_model_dir(self.task, self.mask.kind, self.mask.n_examples,
                                    self.mask_seed, self.results)

    def record(self) -> dict:
        """Plain dict for Snakemake params / analysis scripts; `steps` and `eval_every`
        bound what the analysis reads of the run (analysis.aggregate: the study's budget)."""
        return {"task": self.task, "method": self.method, "seed": self.seed, "dir": self.dir,
                "steps": self.settings.steps, "eval_every": self.settings.eval_every}


@dataclass
class Study:
    profile: str
    config: dict                      # validated, with schema defaults filled in
    runs: dict                        # (task, method, seed) -> StudyRun, in config order
    tables: dict = field(default_factory=dict)     # name -> TableSettings, in config order
    figures: dict = field(default_factory=dict)    # name -> FigureSettings, in config order
    analysis: AnalysisSettings = field(default_factory=AnalysisSettings)
    baselines_dir: Path = BASELINES_DIR   # where its `baselines:` folders are (sd.baselines)

    @property
    def results(self) -> str:
        """Root folder of everything this study writes (runs, masks, tables, figures)."""
        return self.config["results"]

    @property
    def experiments(self) -> dict:
        return self.config["experiments"]

    @property
    def baselines(self) -> list[str]:
        return self.config["baselines"]

    def baseline_methods(self) -> dict:
        """Method name -> sd.baselines.Baseline, over the folders the study enables."""
        return method_owners(self.baselines, self.baselines_dir)

    def idle_baseline_methods(self) -> dict:
        """Method name -> Baseline, over the folders it does not enable."""
        return {m: b for m, b in method_owners(None, self.baselines_dir).items()
                if b.name not in self.baselines}

    def trains_distracted(self, method: str) -> bool:
        """Whether a run of `method` trains on the distracted env: a core method by its row
        of configs/methods.yaml (METHOD@SPEC by its METHOD), a baseline's by its folder's
        baseline.yaml (sd.baselines.BaselineMethod.distracted)."""
        from sd.methods import load_method, method_names, split_method
        if split_method(method)[0] in method_names():
            return load_method(method).distracted
        return self.baseline_methods()[method].methods[method].distracted

    def train_config(self, run: StudyRun) -> dict:
        """A run's settings as `sd train --config` reads them, i.e. its run.yaml
        (RunSettings.train_config): the one place the study's settings become the training
        config. The study's videos are left out when unset (run.yaml as before the key
        existed) and for clean-env runs, which draw no video: their finished folders stay
        valid whatever the videos."""
        videos = self.config.get("videos") if self.trains_distracted(run.method) else None
        return run.settings.train_config(run.task, run.method, run.seed, videos=videos)

    def run_settings(self, experiment: str) -> RunSettings:
        """An experiment's budget: the study's `run:` with the experiment's own over it."""
        return _run_settings(self.config, experiment)

    def select(self, experiments, methods=None, tasks=None) -> list[StudyRun]:
        """Runs of `experiments`, optionally only `methods` / `tasks`, in config order."""
        wanted = set(experiments)
        return [r for r in self.runs.values()
                if wanted & set(r.experiments)
                and (methods is None or r.method in methods)
                and (tasks is None or r.task in tasks)]

    def output_runs(self, spec: TableSettings | FigureSettings) -> list[StudyRun]:
        """The runs a table or figure needs."""
        return self.select(spec.experiments, spec.methods, spec.tasks)

    def output_methods(self, spec: TableSettings | FigureSettings) -> list[str]:
        """The methods a table or figure shows: its own list, else its experiments', in order."""
        return list(spec.methods or dict.fromkeys(
            m for e in spec.experiments for m in self.experiments[e]["methods"]))

    def output_tasks(self, spec: TableSettings | FigureSettings) -> list[str]:
        return list(spec.tasks or dict.fromkeys(
            t for e in spec.experiments for t in self.experiments[e]["tasks"]))

    def mask_fits(self) -> list[tuple[str, str, int, int]]:
        """(task, model, n_examples, seed) of every fitted mask model a run needs."""
        fits = {(r.task, r.mask.kind, r.mask.n_examples, r.mask_seed)
                for r in self.runs.values() if r.mask_model_dir}
        return sorted(fits)

    def mask_sources(self) -> list[tuple[str, str, int]]:
        """(task, spec, seed) of every mask source a run uses (fitted or corrupted GT),
        for `sd masks eval`. Corrupted GT has no fitted model; it is evaluated with the
        study's mask seed (0 when that is "run")."""
        seed = self.config["masks"]["seed"]
        sources = set()
        for r in self.runs.values():
            if r.mask is not None:
                sources.add((r.task, r.mask.text, r.mask_seed if r.mask_model_dir else
                             (0 if seed == "run" else seed)))
        return sorted(sources)

    def mask_eval_csv(self, task: str, spec: str, seed: int) -> str:
        return f"{self.results}/masks/{paths.task_slug(task)}/{spec}/seed{seed}/eval.csv"

    def budget_lines(self, experiments) -> list[str]:
        """One line per experiment: what budget produced its runs (printed under tables),
        with every `set` override that changes results (a baseline's utd, the batch; not
        checkpointing or logging) and the study's videos when not the builtin clips."""
        from sd.agent.config import RESUMABLE_CHANGES

        quiet = RESUMABLE_CHANGES | {"log_every", "progress"}
        lines = []
        for name in experiments:
            s = self.run_settings(name)
            seeds = self.experiments[name].get("seeds", self.config["seeds"])
            extra = [f"prefill {s.prefill:,}"] if s.prefill is not None else []
            extra += [f"{k}={v}" for k, v in s.overrides.items() if k not in quiet]
            if self.config.get("videos"):
                extra.append(f"videos {self.config['videos']}")
            lines.append(
                f"{name}: {s.steps:,} env steps per run, model size {s.size}, "
                f"train ratio {s.train_ratio:g}, eval every {s.eval_every:,} steps x "
                f"{s.eval_episodes} episodes, render {s.render_quality}, "
                + "".join(f"{e}, " for e in extra) + f"seeds {', '.join(map(str, seeds))}")
        return lines


def profile_names() -> list[str]:
    return sorted(p.stem for p in PROFILES_DIR.glob("*.yaml"))


def known_tasks() -> list[str]:
    # The task table alone (YAML), not the simulators: the Snakefile stays quick to parse.
    from sd.envs.tasks import task_names
    return task_names()


def load_study(config: dict, *, tasks=None, baselines_dir: Path = BASELINES_DIR) -> Study:
    """Snakemake `config` -> validated, expanded Study (UserError on any problem)."""
    profile = config.get("profile", DEFAULT_PROFILE)
    where = f"configs/study/{profile}.yaml"
    if profile not in profile_names():
        raise unknown("study profile", profile, profile_names())
    try:
        study = yaml.safe_load((PROFILES_DIR / f"{profile}.yaml").read_text()) or {}
    except yaml.YAMLError as exc:
        raise UserError(f"{where}: malformed YAML: {str(exc).splitlines()[0]}") from None
    overrides = {k: _typed(copy.deepcopy(v)) for k, v in config.items() if k not in _NOT_STUDY}
    if overrides:
        where += f" with --config/--configfile keys {', '.join(sorted(overrides))}"
    study.update(overrides)
    study["profile"] = profile
    validate_schema(study, where)
    tasks = sorted(tasks) if tasks is not None else known_tasks()
    _check_names(study, tasks, where, baselines_dir)
    return Study(profile=profile, config=study, runs=_expand_runs(study, where, baselines_dir),
                 tables={n: TableSettings.from_dict(n, t) for n, t in study["tables"].items()},
                 figures={n: FigureSettings.from_dict(n, f) for n, f in study["figures"].items()},
                 analysis=AnalysisSettings.from_dict(study["analysis"]),
                 baselines_dir=Path(baselines_dir))


def _typed(value, nested: bool = False):
    """A --config value with the numbers and booleans inside its lists and mappings typed.
    Snakemake types a --config value's top level (int, float, bool), but reads a list or
    mapping with YAML's BaseLoader, which leaves every scalar in it a string: `--config
    'seeds=[2,3]'` arrives as ['2', '3']. A string that YAML reads as a number becomes one,
    and "true" / "false" booleans; other strings (names, paths, YAML 1.1's "yes" / "on")
    stay as they are. --configfile values are typed already and pass through unchanged."""
    if isinstance(value, dict):
        return {k: _typed(v, True) for k, v in value.items()}
    if isinstance(value, list):
        return [_typed(v, True) for v in value]
    if nested and isinstance(value, str):
        if value.lower() in ("true", "false"):
            return value.lower() == "true"
        try:
            parsed = yaml.safe_load(value)
        except yaml.YAMLError:
            return value
        if isinstance(parsed, (int, float)) and not isinstance(parsed, bool):
            return parsed
    return value


def validate_schema(study: dict, where: str) -> None:
    """Snakemake's `validate` (fills schema defaults), its error turned into one line."""
    import jsonschema
    from snakemake.exceptions import WorkflowError
    from snakemake.utils import validate

    try:
        validate(study, str(SCHEMA))
    except WorkflowError as exc:
        # Snakemake flattens the jsonschema error into a long text; the error itself is
        # the context of the WorkflowError (raised inside its `except`).
        cause = exc.__context__
        if not isinstance(cause, jsonschema.ValidationError):
            raise UserError(f"{where}: {str(exc).splitlines()[0]}") from None
        raise UserError(f"{where}: {_one_line(cause)}") from None


def _one_line(error) -> str:
    """A jsonschema ValidationError -> 'at experiments.dmc: unknown key 'sed'; valid: ...'."""
    at = ".".join(map(str, error.absolute_path)) or "top level"
    schema, value = error.schema, error.instance
    if error.validator == "additionalProperties" and "properties" in schema:
        extra = sorted(set(value) - set(schema["properties"]))
        return (f"at {at}: unknown key {extra[0]!r}; valid: "
                f"{', '.join(sorted(schema['properties']))}")
    if error.validator == "enum":
        return f"at {at}: bad value {value!r}; valid: {', '.join(map(str, error.validator_value))}"
    if error.validator == "required":
        missing = [k for k in error.validator_value if k not in value]
        return f"at {at}: missing key {missing[0]!r} (required: {', '.join(error.validator_value)})"
    if error.validator == "oneOf" and error.context:
        # a name or a list of names (a figure's `reference`): a bad name is reported as itself;
        # a list that is wrong as a list (empty, a name twice) by what is wrong with it
        depth = len(error.absolute_path)
        names = [e for e in error.context if e.validator == "enum"
                 and (isinstance(value, str) or len(e.absolute_path) > depth)]
        if names:
            return _one_line(max(names, key=lambda e: len(e.absolute_path)))
        as_list = [e for e in error.context if e.validator in ("minItems", "uniqueItems")]
        if isinstance(value, list) and as_list:
            return f"at {at}: {as_list[0].message.splitlines()[0]}"
    if error.validator == "anyOf":
        options = [repr(o["const"]) if "const" in o else f"{o.get('type', 'a value')}"
                   + (f" >= {o['minimum']}" if "minimum" in o else "") for o in error.validator_value]
        return f"at {at}: bad value {value!r}; valid: {' or '.join(options)}"
    if error.validator == "pattern" and at == "results":
        return (f"at {at}: bad folder {value!r}: use letters, digits, '_', '.' and '-' in names "
                f"separated by '/' (relative to the repository, or absolute)")
    if error.validator == "pattern":
        return f"at {at}: bad name {value!r}: use lower-case letters, digits and '-'"
    return f"at {at}: {error.message.splitlines()[0]}"


def _check_names(study: dict, tasks, where: str, baselines_dir: Path) -> None:
    available = baseline_names(baselines_dir)
    try:   # every folder, enabled or not: the rules name the methods of those not enabled too
        method_owners(None, baselines_dir)
    except UserError as exc:
        raise UserError(f"{where}: {exc}") from None
    for name in study["baselines"]:
        if name not in available:
            raise UserError(f"{where}: at baselines: unknown baseline {name!r}; valid "
                            f"(folders under baselines/ with a rules.smk): {', '.join(available) or 'none'}")
    methods = _method_names()
    provided = method_owners(study["baselines"], baselines_dir)
    for name, info in provided.items():
        if name in methods:
            raise UserError(f"{where}: baseline {info.name!r} has the name of a method in configs/methods.yaml")
    for exp_name, exp in study["experiments"].items():
        at = f"at experiments.{exp_name}"
        for task in exp["tasks"]:
            if task not in tasks:
                raise UserError(f"{where}: {at}.tasks: " + str(unknown("task", task, tasks)))
        for method in exp["methods"]:
            try:
                method_mask_spec(method, provided, baselines_dir)
            except UserError as exc:
                raise UserError(f"{where}: {at}.methods: {exc}") from None
            info = provided.get(method)
            for task in exp["tasks"] if info else ():
                if not info.supports(task):
                    raise UserError(f"{where}: {at}: baseline {method!r} does not run on {task} "
                                    f"(it supports {', '.join(info.suites)} tasks; "
                                    f"baselines/{info.name}/{META_FILE})")
    for kind in ("tables", "figures"):
        for out_name, spec in study[kind].items():
            at = f"at {kind}.{out_name}"
            for exp_name in spec["experiments"]:
                if exp_name not in study["experiments"]:
                    raise UserError(f"{where}: {at}.experiments: "
                                    + str(unknown("experiment", exp_name, study["experiments"])))
            exps = [study["experiments"][e] for e in spec["experiments"]]
            if kind == "tables" and spec.get("kind") == "peer-check" and (
                    len(spec.get("methods", ())) != 2 or len(set(spec["methods"])) != 2):
                raise UserError(f"{where}: {at}.methods: a peer-check table compares two different "
                                f"methods, [ours, peer]; got {spec.get('methods', 'none')}")
            if kind == "tables" and "after" in spec and spec.get("kind") != "peer-check":
                raise UserError(f"{where}: {at}.after: only a peer-check table has it")
            for key in ("methods", "tasks"):
                offered = {x for e in exps for x in e[key]}
                for item in spec.get(key, ()):
                    if item not in offered:
                        raise UserError(f"{where}: {at}.{key}: {item!r} is not in its experiments; "
                                        f"valid: {', '.join(sorted(offered))}")


@functools.lru_cache(maxsize=None)
def _method_names() -> tuple[str, ...]:
    from sd.methods import method_names
    return tuple(method_names())


def method_mask_spec(method: str, baselines=(), baselines_dir: Path = BASELINES_DIR) -> MaskSpec | None:
    """Check a method name; return its mask-model spec (None for baselines and methods
    without a mask model). `baselines`: the method names the study's baselines provide.
    UserError names the bad part and the valid choices."""
    from sd.methods import load_method, split_method

    if method in baselines:
        return None
    base, _ = split_method(method)
    if base not in _method_names():
        folder = method_owners(None, baselines_dir).get(method)
        if folder is not None:             # a baseline's method, its folder not enabled
            raise UserError(f"method {method!r} is the baseline baselines/{folder.name}/: "
                            f"add {folder.name} to the study's `baselines:` list")
        raise unknown("method", method, [*_method_names(), *baselines])
    spec = load_method(method)  # raises UserError for a @SPEC on a method without masks
    if spec.mask_source != "model":
        return None
    try:
        return parse_spec(spec.mask_model)
    except UserError as exc:
        raise UserError(f"method {method!r}: {exc}") from None


def _run_settings(study: dict, experiment: str) -> RunSettings:
    """The budget of `experiment`: the study's `run:` with the experiment's `run:` over it
    (shallow: an experiment's `set:` replaces the study's)."""
    return RunSettings.from_dict({**study["run"], **study["experiments"][experiment].get("run", {})})


def _expand_runs(study: dict, where: str, baselines_dir: Path = BASELINES_DIR) -> dict:
    runs: dict = {}
    mask_seed = study["masks"]["seed"]
    provided = method_owners(study["baselines"], baselines_dir)
    for exp_name, exp in study["experiments"].items():
        settings = _run_settings(study, exp_name)
        for task in exp["tasks"]:
            for method in exp["methods"]:
                for seed in exp.get("seeds", study["seeds"]):
                    key = (task, method, seed)
                    if key in runs:
                        old = runs[key]
                        if old.settings != settings:
                            raise UserError(
                                f"{where}: run {task} {method} seed {seed} is in experiments "
                                f"{old.experiments[0]} and {exp_name} with different settings "
                                f"({', '.join(settings.changed(old.settings))}); give them the same budget")
                        runs[key] = StudyRun(**{**old.__dict__, "experiments": (*old.experiments, exp_name)})
                        continue
                    mask = method_mask_spec(method, provided, baselines_dir)
                    runs[key] = StudyRun(
                        task=task, method=method, seed=seed, settings=settings,
                        experiments=(exp_name,), baseline=method in provided,
                        results=study["results"],
                        mask=mask, mask_seed=(seed if mask_seed == "run" else mask_seed)
                        if mask is not None and mask.kind in FITTED_KINDS else None)
    return runs
