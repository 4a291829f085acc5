"""Display names: `dmc/cartpole-swingup` -> "Cartpole Swingup", `sd-approx@persam-1` ->
"SD^PerSAM_1" (Markdown/plots) or "SD$^{\\textrm{PerSAM}}_{1}$" (LaTeX), as in the paper."""
from __future__ import annotations

import re
from pathlib import Path

from sd.methods import METHODS_FILE, method_table, split_method  # noqa: F401 (METHODS_FILE re-exported)

_BASE = {
    "dreamer": "Dreamer",
    "dreamer-star": "Dreamer*",
    "sd-gt": "SD^GT",
    "sd-gt-ground": "SD^GT (+ground)",
    "as-input": "As Input",
    "naive-l2": "Naive L2",
    "no-sg": "No SG",
}
_BASE_TEX = {
    "dreamer": "Dreamer",
    "dreamer-star": "Dreamer*",
    "sd-gt": r"SD$^{\textrm{GT}}$",
    "sd-gt-ground": r"SD$^{\textrm{GT}}$ (+ground)",
    "as-input": "As Input",
    "naive-l2": r"Naive $L_2$",
    "no-sg": "No SG",
}
_MODEL = {"persam": "PerSAM", "segformer": "SegFormer"}
# Mask models that, without pretrained weights, are offline substitutes (sd masks fit
# --weights unset: SegFormer's architecture trained from the N examples alone). Their
# labels carry OFFLINE_MARK so no table or legend passes them off as the paper's pretrained
# models. Every labelling function takes the study's pretrained models as an argument
# (`pretrained=("segformer",)` when masks.weights.segformer is set); nothing is global.
OFFLINE_CAPABLE = ("segformer",)
OFFLINE_MARK = " (offline)"
OFFLINE_NOTE = ("(offline) = the SegFormer MiT-b0 architecture trained from the N examples "
                "alone, without pretraining: an offline substitute for the paper's pretrained "
                "model (set masks.weights.segformer to use pretrained weights).")


def mask_model(method: str) -> str | None:
    """The method's mask model: its @MODEL, else the table's default (sd-approx's
    segformer-5), None for methods without one and for baselines."""
    base, model = split_method(method)
    return model or (method_table().get(base) or {}).get("mask_model")


def is_offline(method: str, pretrained=()) -> bool:
    """Whether the method's mask model is an offline substitute: an OFFLINE_CAPABLE model
    that the study gives no pretrained weights (`pretrained`: the models that have them,
    e.g. ("segformer",) when masks.weights.segformer is set)."""
    model = (mask_model(method) or "").partition("-")[0]
    return model in OFFLINE_CAPABLE and model not in set(pretrained)


def offline_note(methods, pretrained=()) -> str | None:
    """OFFLINE_NOTE if any of `methods` is labelled offline (for table notes and footnotes)."""
    return OFFLINE_NOTE if any(is_offline(m, pretrained) for m in methods) else None


def task_label(task: str) -> str:
    domain, _, name = task.partition("/")
    words = name.replace("-", " ").title()
    return words if domain == "dmc" else f"MW {words}"


def _spec_parts(spec: str) -> tuple[str, str | None]:
    """`persam-1` -> ("PerSAM", "1"); `corrupt-drop0.3` -> ("corrupt-drop0.3", None)."""
    if m := re.fullmatch(r"([a-z]+)-([0-9]+)", spec):
        return _MODEL.get(m[1], m[1]), m[2]
    return spec, None


# The baselines/ beside this analysis/ (the workflow's own): a copy of the workflow with a
# folder of its own added, as the pipeline tests make, labels that folder's methods, though
# the `sd` it imports (and sd.baselines.BASELINES_DIR) is the installed suite's.
BASELINES_DIR = Path(__file__).resolve().parent.parent / "baselines"


def _baseline_label(method: str, key: str) -> str | None:
    """The label a baseline folder's baseline.yaml gives its method (sd.baselines), None for
    a method no folder provides."""
    from sd.baselines import baseline_method
    entry = baseline_method(method, BASELINES_DIR)
    if entry is None:
        return None
    if key == "tex":
        return entry.tex or tex_escape(entry.label)
    return entry.label


def method_label(method: str, pretrained=()) -> str:
    if (label := _baseline_label(method, "label")) is not None:
        return label
    mark = OFFLINE_MARK if is_offline(method, pretrained) else ""
    base, spec = split_method(method)
    if base == "sd-approx":
        model, n = _spec_parts(mask_model(method))
        return (f"SD^{model}_{n}" if n else f"SD^{model}") + mark
    label = _BASE.get(base, base)
    if spec:
        model, n = _spec_parts(spec)
        label += f" ({model}_{n}{', offline' if mark else ''})" if n else f" ({model})"
    return label


def method_label_tex(method: str, pretrained=()) -> str:
    if (label := _baseline_label(method, "tex")) is not None:
        return label
    mark = OFFLINE_MARK if is_offline(method, pretrained) else ""
    base, spec = split_method(method)
    if base == "sd-approx":
        model, n = _spec_parts(mask_model(method))
        sub = f"_{{{n}}}" if n else ""
        return rf"SD$^{{\textrm{{{tex_escape(model)}}}}}{sub}$" + mark
    label = _BASE_TEX.get(base, tex_escape(base))
    if spec:
        model, n = _spec_parts(spec)
        off = ", offline" if mark else ""
        label += rf" ($\textrm{{{tex_escape(model)}}}_{{{n}}}${off})" if n else f" ({tex_escape(model)})"
    return label


def tex_escape(text: str) -> str:
    return re.sub(r"([&%$#_{}])", r"\\\1", str(text))


def mask_source(method: str) -> str | None:
    """none | gt | model for methods of configs/methods.yaml; None for baselines."""
    entry = method_table().get(split_method(method)[0])
    return entry["mask_source"] if entry else None
