"""The method table (configs/methods.yaml, docs/design.md §4) as specs: one torch-free home
for method names, used by the agent, the analysis and the workflow alike.

A method name is `BASE` or `BASE@MODEL` (e.g. `sd-gt`, `sd-approx@persam-1`,
`naive-l2@corrupt-drop0.3`); `split_method` is the only place that takes one apart, and
`load_method` turns one into a MethodSpec (the table's row, with the model filled in).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, fields, replace
from pathlib import Path

import yaml

from sd.errors import UserError, unknown

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
METHODS_FILE = CONFIG_DIR / "methods.yaml"

_CHOICES = {
    "env": ("distracted", "clean"),
    "encoder_input": ("raw", "masked"),
    "rgb_target": ("raw", "masked", "none"),   # none: no image decoder in the loss
    "mask_source": ("none", "gt", "model"),
}


@dataclass(frozen=True)
class MethodSpec:
    name: str
    description: str
    env: str
    encoder_input: str
    rgb_target: str
    mask_source: str
    mask_model: str | None
    mask_head: bool
    head_stop_grad: bool
    selective_l2: bool
    relevance: str

    @property
    def distracted(self) -> bool:
        return self.env == "distracted"

    @property
    def needs_mask_fm(self) -> bool:
        """Whether transitions need a mask-model mask stored beside the GT mask."""
        return self.mask_source == "model"

    @property
    def relevance_mask_key(self) -> str | None:
        """Replay key of the mask that defines the masked target/input."""
        return {"none": None, "gt": "mask", "model": "mask_fm"}[self.mask_source]

    @property
    def needs_mask_at_test(self) -> bool:
        return self.encoder_input == "masked"

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@functools.lru_cache(maxsize=None)
def _method_table(path: str = str(METHODS_FILE)) -> dict[str, dict]:
    try:
        table = yaml.safe_load(Path(path).read_text())
    except yaml.YAMLError as exc:
        raise UserError(f"malformed method table {path}: {exc}".splitlines()[0]) from None
    if not isinstance(table, dict):
        raise UserError(f"malformed method table {path}: expected a mapping of method names")
    return table


def method_names() -> list[str]:
    return sorted(_method_table())


def split_method(name: str) -> tuple[str, str | None]:
    """`sd-approx@persam-1` -> ("sd-approx", "persam-1"); `sd-gt` -> ("sd-gt", None)."""
    base, _, model = str(name).partition("@")
    return base, model or None


# A method's clean-env twin (the paper's Dreamer*, trained and tested without distractions) is
# its name plus this suffix: dreamer-star in configs/methods.yaml, NAME-star for each
# baseline folder's NAME. These two functions are the only places that spell it.
CLEAN_TWIN_SUFFIX = "-star"


def clean_twin(name: str) -> str:
    """`repo` -> `repo-star`: the method name of `name` on the clean env."""
    return f"{name}{CLEAN_TWIN_SUFFIX}"


def twin_base(name: str) -> str | None:
    """`repo-star` -> `repo`; None for a name that is not a clean-env twin."""
    base = str(name).removesuffix(CLEAN_TWIN_SUFFIX)
    return base if base != name else None


def method_table() -> dict[str, dict]:
    """The rows of configs/methods.yaml by base name."""
    return _method_table()


def load_method(name: str) -> MethodSpec:
    """`sd-gt` or `BASE@MASKMODEL` (e.g. `sd-approx@persam-1`, `naive-l2@corrupt-drop0.3`)."""
    base, mask_model = split_method(name)
    table = _method_table()
    if base not in table:
        raise unknown("method", base, table)
    entry = dict(table[base])
    expected = {f.name for f in fields(MethodSpec)} - {"name"}
    missing, extra = expected - set(entry), set(entry) - expected
    if missing or extra:
        raise UserError(
            f"method {base!r} in {METHODS_FILE.name}: "
            + (f"missing keys {sorted(missing)} " if missing else "")
            + (f"unknown keys {sorted(extra)}; valid: {sorted(expected)}" if extra else "")
        )
    spec = MethodSpec(name=name, **entry)
    if mask_model:
        if spec.mask_source != "model":
            raise UserError(f"method {base!r} uses no mask model, so {name!r} is not valid; "
                            f"only methods with mask_source=model take @MODEL")
        spec = replace(spec, mask_model=mask_model)
    if spec.mask_source == "model" and not spec.mask_model:
        raise UserError(f"method {name!r} needs a mask model: write it as {base}@MODEL-N")
    return check_method(spec)


def check_method(spec: MethodSpec) -> MethodSpec:
    """The rules every spec obeys, whether from the table or built by a baseline."""
    name = spec.name
    for key, choices in _CHOICES.items():
        if getattr(spec, key) not in choices:
            raise UserError(f"method {name!r}: {key}={getattr(spec, key)!r}; valid: {', '.join(choices)}")
    if spec.selective_l2 and not spec.mask_head:
        raise UserError(f"method {name!r}: selective_l2 needs mask_head (mask_SD comes from it)")
    if spec.rgb_target == "none" and (spec.mask_head or spec.selective_l2):
        raise UserError(f"method {name!r}: rgb_target=none (no decoder) takes no mask head")
    if spec.encoder_input == "masked" and spec.mask_source == "none":
        raise UserError(f"method {name!r}: encoder_input=masked needs a mask source")
    return spec
