"""Display names: `dmc/cartpole-swingup` -> "Cartpole Swingup", `sd-approx@persam-1` ->
"SD^PerSAM_1" (Markdown/plots) or "SD$^{\\textrm{PerSAM}}_{1}$" (LaTeX), as in the paper."""
from __future__ import annotations

import contextlib
import re

from sd.methods import METHODS_FILE, method_table, split_method  # noqa: F401 (METHODS_FILE re-exported)

_BASE = {
    "dreamer": "Dreamer",
    "dreamer-star": "Dreamer*",
    "sd-gt": "SD^GT",
    "sd-gt-ground": "SD^GT (+ground)",
    "as-input": "As Input",
    "naive-l2": "Naive L2",
    "no-sg": "No SG",
    "random": "Random",
    "dreamerv3-torch": "DreamerV3 (dreamerv3-torch)",
}
_BASE_TEX = {
    "dreamer": "Dreamer",
    "dreamer-star": "Dreamer*",
    "sd-gt": r"SD$^{\textrm{GT}}$",
    "sd-gt-ground": r"SD$^{\textrm{GT}}$ (+ground)",
    "as-input": "As Input",
    "naive-l2": r"Naive $L_2$",
    "no-sg": "No SG",
    "random": "Random",
    "dreamerv3-torch": "DreamerV3 (dreamerv3-torch)",
}
_MODEL = {"persam": "PerSAM", "segformer": "SegFormer"}
# Mask models that, without pretrained weights, are offline substitutes (sd masks fit
# --weights unset: SegFormer's architecture trained from the N examples alone). Their
# labels carry OFFLINE_MARK so no table or legend passes them off as the paper's pretrained
# models. A study that sets masks.weights.<model> calls set_pretrained([model]).
OFFLINE_CAPABLE = ("segformer",)
OFFLINE_MARK = " (offline)"
OFFLINE_NOTE = ("(offline) = the SegFormer MiT-b0 architecture trained from the N examples "
                "alone, without pretraining: an offline substitute for the paper's pretrained "
                "model (set masks.weights.segformer to use pretrained weights).")
_offline = set(OFFLINE_CAPABLE)


def set_pretrained(models) -> None:
    """Mark which mask models have pretrained weights in this study (the rest of
    OFFLINE_CAPABLE are labelled offline)."""
    _offline.clear()
    _offline.update(set(OFFLINE_CAPABLE) - set(models))


@contextlib.contextmanager
def pretrained(models):
    """set_pretrained(models) for the duration of a table or figure, then back as it was,
    so one study's weights never leak into the labels of the next output drawn."""
    saved = set(_offline)
    set_pretrained(models)
    try:
        yield
    finally:
        _offline.clear()
        _offline.update(saved)


def offline_note(methods) -> str | None:
    """OFFLINE_NOTE if any of `methods` is labelled offline (for table notes and footnotes)."""
    return OFFLINE_NOTE if any(is_offline(m) for m in methods) else None


def mask_model(method: str) -> str | None:
    """The method's mask model: its @MODEL, else the table's default (sd-approx's
    segformer-5), None for methods without one and for baselines."""
    base, model = split_method(method)
    return model or (method_table().get(base) or {}).get("mask_model")


def is_offline(method: str) -> bool:
    return (mask_model(method) or "").partition("-")[0] in _offline


def task_label(task: str) -> str:
    domain, _, name = task.partition("/")
    words = name.replace("-", " ").title()
    return words if domain == "dmc" else f"MW {words}"


def _spec_parts(spec: str) -> tuple[str, str | None]:
    """`persam-1` -> ("PerSAM", "1"); `corrupt-drop0.3` -> ("corrupt-drop0.3", None)."""
    if m := re.fullmatch(r"([a-z]+)-([0-9]+)", spec):
        return _MODEL.get(m[1], m[1]), m[2]
    return spec, None


def method_label(method: str) -> str:
    mark = OFFLINE_MARK if is_offline(method) else ""
    base, spec = split_method(method)
    if base == "sd-approx":
        model, n = _spec_parts(mask_model(method))
        return (f"SD^{model}_{n}" if n else f"SD^{model}") + mark
    label = _BASE.get(base, base)
    if spec:
        model, n = _spec_parts(spec)
        label += f" ({model}_{n}{', offline' if mark else ''})" if n else f" ({model})"
    return label


def method_label_tex(method: str) -> str:
    mark = OFFLINE_MARK if is_offline(method) else ""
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
