"""The catalogue of the suite's closed sets: each valid name with a one-line description
(`sd list tasks|methods|mask-models|profiles`), and the short lists of choices that every
command's `--help` names (`tasks_help`, `methods_help`, ...). Read from the registries the
code itself uses (the task table, the method table, the mask-model spec forms, the
baseline folders, configs/study/), each imported only when asked, so `sd --help` stays
instant. Every subcommand's parser imports its help text from here; the top CLI (sd.cli)
only assembles the subcommands."""
from __future__ import annotations

from sd.errors import UserError
from sd.methods import method_table

_SUITES = {"dmc": "DeepMind Control", "metaworld": "Meta-World v3"}

# Descriptions of the mask-model spec forms, by kind (sd.masks.base) and corruption op
# (sd.masks.corrupted); a kind or op without one is listed as "(no description)".
_MASK_KINDS = {
    "segformer": ("segformer-N", "SegFormer MiT-b0 fitted on N examples by `sd masks fit` "
                  "(offline substitute trained from the examples alone unless pretrained "
                  "weights are given), e.g. segformer-5"),
    "persam": ("persam-1", "PerSAM, training-free one-shot personalisation of SAM; needs SAM "
               "weights (masks.weights.persam in the study or $SD_SAM_WEIGHTS)"),
}
_CORRUPT_OPS = {
    "drop": "the GT mask with each relevant part dropped with probability P per frame",
    "flicker": "the GT mask replaced by an empty one with probability P per frame",
    "erode": "the GT mask eroded by K pixels (disk of radius K)",
    "dilate": "the GT mask dilated by K pixels (disk of radius K)",
}
_CORRUPT_EXAMPLE = {"drop": "0.3", "flicker": "0.2", "erode": "1", "dilate": "2"}


def takes_model(entry: dict) -> bool:
    """Methods whose mask comes from a mask model accept METHOD@MODEL (sd.methods.load_method)."""
    return isinstance(entry, dict) and entry.get("mask_source") == "model"


def task_entries() -> list[tuple[str, str]]:
    from sd.envs import TASKS
    from sd.envs.tasks import load_tasks
    specs = load_tasks()
    rows = []
    for name in TASKS:
        spec = specs[name]
        # DMC tasks keep the suite's own reward (`cartpole/swingup_sparse` is DMC's sparse
        # task); Meta-World's `reward` says whether the success-only variant is used.
        reward = f", {spec.reward} reward" if spec.suite == "metaworld" else ""
        rows.append((name, f"{_SUITES.get(spec.suite, spec.suite)} {spec.env}{reward}; "
                           f"relevance variants: {', '.join(spec.relevance)}"))
    return rows


def method_entries() -> list[tuple[str, str]]:
    rows = []
    for name, entry in method_table().items():          # in the table's order
        entry = entry if isinstance(entry, dict) else {}
        desc = str(entry.get("description") or "(no description)")
        if takes_model(entry):
            default = entry.get("mask_model")
            desc += (f" [takes @MODEL, default {default}]" if default else " [needs @MODEL]")
            name += "[@MODEL]" if default else "@MODEL"
        rows.append((name, desc))
    from sd.baselines import BASELINES_DIR, load_baselines
    for folder in load_baselines().values():
        for name, entry in folder.methods.items():
            label = f"{entry.label}: " if entry.label != name else ""
            rows.append((name, f"{label}baseline {BASELINES_DIR.name}/{folder.name}/, for a study that "
                               f"lists {folder.name} under `baselines:`; not a `sd train` method"))
    return rows


def mask_model_entries() -> list[tuple[str, str]]:
    from sd.masks.base import FITTED_KINDS
    from sd.masks.corrupted import OPS, PROBABILITY_OPS
    rows = [_MASK_KINDS.get(kind, (f"{kind}-N", "(no description)")) for kind in FITTED_KINDS]
    for op in OPS:
        value = "P" if op in PROBABILITY_OPS else "K"
        example = f"corrupt-{op}{_CORRUPT_EXAMPLE.get(op, '1')}"
        rows.append((f"corrupt-{op}{value}",
                     f"{_CORRUPT_OPS.get(op, '(no description)')}, e.g. {example}"))
    rows.append(("corrupt-OP+OP...", "several corruptions applied in the order written, "
                                     "e.g. corrupt-drop0.2+erode1"))
    return rows


def profile_entries() -> list[tuple[str, str]]:
    import yaml
    from analysis import paths
    from analysis.study import DEFAULT_PROFILE, PROFILES_DIR, profile_names
    rows = []
    for name in profile_names():
        path = PROFILES_DIR / f"{name}.yaml"
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError:
            data = {"description": "(malformed YAML)"}
        desc = " ".join(str(data.get("description") or "(no description)").split())
        desc = desc.removeprefix(f"{name} profile: ")
        root = data.get("results") or paths.RESULTS
        label = f"{name} (default)" if name == DEFAULT_PROFILE else name
        rows.append((label, f"{desc} [outputs in {root}/; configs/study/{name}.yaml]"))
    return rows


CATEGORIES = {"tasks": task_entries, "methods": method_entries,
              "mask-models": mask_model_entries, "profiles": profile_entries}


def format_entries(rows: list[tuple[str, str]]) -> str:
    width = max((len(name) for name, _ in rows), default=0)
    return "\n".join(f"{name:<{width}}  {desc}" for name, desc in rows)


# Choices for --help (cheap: the task table and mask parser are loaded by the parser anyway).

def tasks_help() -> str:
    """The task names, a `-sparse` twin folded in as NAME[-sparse]."""
    from sd.envs import TASKS
    names = [n + ("[-sparse]" if n + "-sparse" in TASKS else "") for n in TASKS
             if not (n.endswith("-sparse") and n.removesuffix("-sparse") in TASKS)]
    return f"one of {', '.join(names)} (`sd list tasks`)"


def methods_help() -> str:
    try:
        table = method_table()
    except UserError as exc:          # --help still works; `sd train` reports it properly
        return f"a method of configs/methods.yaml ({exc})"
    plain = [n for n in table if not takes_model(table[n])]
    model = [n for n in table if takes_model(table[n])]
    from sd.masks.base import FITTED_KINDS
    forms = ", ".join([_MASK_KINDS.get(k, (f"{k}-N",))[0] for k in FITTED_KINDS] + ["corrupt-OP"])
    defaults = sorted({str(table[n].get("mask_model")) for n in model if table[n].get("mask_model")})
    text = f"one of {', '.join(plain)}"
    if model:
        text += (f"; or {', '.join(model)}, optionally with @MODEL (MODEL: {forms}; "
                 f"default {' / '.join(defaults) or 'none'}; e.g. {model[0]}@segformer-10)")
    return text + " (`sd list methods`, `sd list mask-models`)"


def mask_specs_help(corrupt_only: bool = False) -> str:
    """The spec forms sd.masks.base.parse_spec names in its own error message."""
    from sd.masks.specs import SPEC_FORMS
    forms = [f for f in SPEC_FORMS if f.startswith("corrupt-") or not corrupt_only]
    return f"{', '.join(forms)}, ... (`sd list mask-models`)"


def relevance_help() -> str:
    from sd.envs.tasks import load_tasks
    variants = dict.fromkeys(v for spec in load_tasks().values() for v in spec.relevance)
    return f"relevant-set variant of configs/tasks.yaml: {' | '.join(variants)} (per task: `sd list tasks`)"
