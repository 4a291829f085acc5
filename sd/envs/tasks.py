"""The task table (`configs/tasks.yaml`) as validated `TaskSpec`s.

The table is data the user edits (which geoms are relevant is domain knowledge), so every
malformed entry is a `UserError` naming the task, the field and the valid choices.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import yaml

from sd.errors import UserError, unknown

CONFIG_DIR = Path(__file__).resolve().parent.parent.parent / "configs"
TASKS_FILE = CONFIG_DIR / "tasks.yaml"

SUITES = ("dmc", "metaworld")
REWARDS = ("dense", "sparse")
ORIENTATIONS = ("none", "rot180", "flipud")
SELECTOR_KEYS = ("geoms", "bodies", "subtrees", "exclude_geoms", "exclude_bodies",
                 "exclude_subtrees")
_REQUIRED = ("suite", "env", "camera", "orientation", "episode_env_steps", "reward",
             "background", "relevance")
_OPTIONAL = ("sparse_variant",)


@dataclass(frozen=True)
class TaskSpec:
    name: str                     # e.g. "dmc/cartpole-swingup", "metaworld/drawer-open-sparse"
    suite: str                    # dmc | metaworld
    env: str                      # dmc: "domain/task"; metaworld: "drawer-open-v3"
    camera: int | str             # camera id or name
    orientation: str              # none | rot180 | flipud (see tasks.yaml)
    episode_env_steps: int        # time limit in simulator steps (truncation)
    reward: str                   # dense | sparse
    background: dict              # geom selector of extra background geoms
    relevance: dict               # variant -> part -> geom selector (insertion-ordered)

    def relevance_variant(self, variant: str) -> dict:
        if variant not in self.relevance:
            raise unknown(f"relevance variant for {self.name}", variant, self.relevance)
        return self.relevance[variant]


def _check_selector(where: str, selector) -> dict:
    if selector is None:
        return {}
    if not isinstance(selector, dict):
        raise UserError(f"{where}: expected a mapping with keys {', '.join(SELECTOR_KEYS)}; "
                        f"got {selector!r}")
    for key, names in selector.items():
        if key not in SELECTOR_KEYS:
            raise unknown(f"selector key in {where}", key, SELECTOR_KEYS)
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise UserError(f"{where}.{key}: expected a list of names, got {names!r}")
    return dict(selector)


def _parse_entry(name: str, entry, path: Path) -> list[TaskSpec]:
    where = f"{path.name}: task {name!r}"
    if not isinstance(entry, dict):
        raise UserError(f"{where}: expected a mapping of fields")
    missing = [k for k in _REQUIRED if k not in entry]
    extra = [k for k in entry if k not in _REQUIRED + _OPTIONAL]
    if missing:
        raise UserError(f"{where}: missing fields {missing}")
    if extra:
        raise unknown(f"field in {where}", extra[0], _REQUIRED + _OPTIONAL)
    for key, choices in (("suite", SUITES), ("reward", REWARDS),
                         ("orientation", ORIENTATIONS)):
        if entry[key] not in choices:
            raise unknown(f"{key} in {where}", entry[key], choices)
    if not isinstance(entry["camera"], (int, str)):
        raise UserError(f"{where}: camera must be an id or a name, got {entry['camera']!r}")
    steps = entry["episode_env_steps"]
    if not isinstance(steps, int) or steps < 1:
        raise UserError(f"{where}: episode_env_steps must be a positive integer, got {steps!r}")
    relevance = entry["relevance"]
    if not isinstance(relevance, dict) or "default" not in relevance:
        raise UserError(f"{where}: relevance must map variant names to parts and have a "
                        f"'default' variant")
    parsed_relevance = {}
    for variant, parts in relevance.items():
        if not isinstance(parts, dict) or not parts:
            raise UserError(f"{where}: relevance variant {variant!r} must map part names "
                            f"to geom selectors")
        if len(parts) > 254:
            raise UserError(f"{where}: relevance variant {variant!r} has {len(parts)} parts; "
                            f"at most 254 fit obs['parts'] (uint8)")
        parsed_relevance[str(variant)] = {
            str(part): _check_selector(f"{where}.relevance.{variant}.{part}", selector)
            for part, selector in parts.items()}
    sparse_variant = entry.get("sparse_variant", False)
    if sparse_variant and entry["suite"] != "metaworld":
        raise UserError(f"{where}: sparse_variant is for metaworld tasks (DMC sparse tasks "
                        f"are DMC tasks of their own)")
    base = TaskSpec(
        name=name, suite=entry["suite"], env=str(entry["env"]), camera=entry["camera"],
        orientation=entry["orientation"], episode_env_steps=steps, reward=entry["reward"],
        background=_check_selector(f"{where}.background", entry["background"]),
        relevance=parsed_relevance)
    specs = [base]
    if sparse_variant:
        specs.append(TaskSpec(**{**base.__dict__, "name": f"{name}-sparse", "reward": "sparse"}))
    return specs


@functools.lru_cache(maxsize=None)
def load_tasks(path: str = str(TASKS_FILE)) -> dict[str, TaskSpec]:
    """All tasks of the table, by name (Meta-World `-sparse` variants included)."""
    path = Path(path)
    try:
        table = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise UserError(f"task table not found: {path}") from None
    except yaml.YAMLError as exc:
        raise UserError(f"malformed task table {path}: {exc}".splitlines()[0]) from None
    if not isinstance(table, dict):
        raise UserError(f"malformed task table {path}: expected a mapping of task names")
    tasks: dict[str, TaskSpec] = {}
    for name, entry in table.items():
        if str(name).startswith("_"):                 # shared blocks for YAML anchors
            continue
        for spec in _parse_entry(str(name), entry, path):
            if spec.name in tasks:
                raise UserError(f"{path.name}: task {spec.name!r} is defined twice")
            tasks[spec.name] = spec
    return tasks


def task_names() -> list[str]:
    return sorted(load_tasks())


def get_task(name: str) -> TaskSpec:
    tasks = load_tasks()
    if name not in tasks:
        raise unknown("task", name, tasks)
    return tasks[name]
