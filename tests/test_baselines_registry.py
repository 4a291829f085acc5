"""The baseline registry (sd.baselines): what a folder under baselines/ says about itself,
read from hand-made folders, and the one-line errors for folders that break the contract."""
import subprocess
import sys

import pytest

from sd.baselines import (baseline_method, baseline_names, core_names, load_baseline,
                          method_owners)
from sd.errors import UserError


def folder(root, name, meta=None, rules=True, train=False):
    path = root / name
    path.mkdir()
    if rules:
        (path / "rules.smk").write_text("# rule baseline_...\n")
    if meta is not None:
        (path / "baseline.yaml").write_text(meta)
    if train:
        (path / "train.py").write_text("NAME = 'x'\n")
    return path


def test_a_folder_names_its_methods_labels_suites_and_core(tmp_path):
    folder(tmp_path, "my-bl", "core: true\nsuites: [dmc]\nmethods:\n"
           "  my-bl: {label: My BL (V3 backbone), tex: My BL$^*$}\n  my-bl-star: {label: My BL*}\n",
           train=True)
    folder(tmp_path, "plain")                              # no baseline.yaml: one method, its name
    folder(tmp_path, "notes", rules=False)                 # no rules.smk: not a baseline
    assert baseline_names(tmp_path) == ["my-bl", "plain"]
    bl = load_baseline("my-bl", tmp_path)
    assert list(bl.methods) == ["my-bl", "my-bl-star"] and bl.core and bl.rule_name == "baseline_my_bl"
    assert bl.supports("dmc/cheetah-run") and not bl.supports("metaworld/coffee-button")
    assert bl.methods["my-bl"].tex == "My BL$^*$" and bl.methods["my-bl-star"].tex is None
    assert bl.methods["my-bl"].distracted and not bl.methods["my-bl-star"].distracted
    assert bl.method_regex == r"my\-bl|my\-bl\-star"
    plain = load_baseline("plain", tmp_path)
    assert list(plain.methods) == ["plain"] and plain.suites is None and not plain.core
    assert plain.methods["plain"].label == "plain" and plain.supports("metaworld/coffee-button")
    assert {m: b.name for m, b in method_owners(None, tmp_path).items()} == {
        "my-bl": "my-bl", "my-bl-star": "my-bl", "plain": "plain"}
    assert set(method_owners(["plain"], tmp_path)) == {"plain"}
    assert core_names(tmp_path) == ["my-bl"]
    assert baseline_method("my-bl-star", tmp_path).label == "My BL*"
    assert baseline_method("dreamer", tmp_path) is None


@pytest.mark.parametrize("meta,message", [
    ("methods: [a, b]\n", "methods must map method names to {label, tex}"),
    ("colour: red\n", "expected a mapping with keys ['core', 'methods', 'suites']"),
    ("methods:\n  bad: {label: B, colour: red}\n", "methods.bad: expected keys ['label', 'tex']"),
    ("core: yes please\n", "core must be true or false, not 'yes please'"),
    ("core: true\n", "core: true, but the folder has no train.py"),
    ("methods: {a: [\n", "malformed"),
    ("suites: dmc\n", "suites must be a list of task domains (e.g. [dmc, metaworld]), not 'dmc'"),
    ("methods:\n  bad: {label: [B]}\n", "methods.bad: label and tex must be text"),
    ("methods:\n  1: {label: B}\n", "methods must map method names to {label, tex}"),
])
def test_a_malformed_baseline_yaml_is_one_line_naming_the_file(tmp_path, meta, message):
    folder(tmp_path, "bad", meta)
    with pytest.raises(UserError) as exc:
        load_baseline("bad", tmp_path)
    text = str(exc.value)
    assert message in text and "bad/baseline.yaml" in text and "\n" not in text


def test_two_folders_with_one_method_are_one_line(tmp_path):
    folder(tmp_path, "a", "methods:\n  shared: {label: A}\n")
    folder(tmp_path, "b", "methods:\n  shared: {label: B}\n")
    with pytest.raises(UserError, match=r"^baselines a/ and b/ both provide method 'shared'"):
        method_owners(None, tmp_path)


def test_an_unknown_baseline_names_the_folders(tmp_path):
    folder(tmp_path, "one")
    with pytest.raises(UserError, match=r"^unknown baseline 'two'; valid: one$"):
        load_baseline("two", tmp_path)


def test_the_shipped_folders():
    owners = method_owners()
    assert set(baseline_names()) >= {"dreamerpro", "dreamerv3-torch", "random", "repo", "tdmpc2", "tia"}
    assert owners["random"].methods["random"].label == "Random"
    assert owners["tia-star"].name == "tia" and owners["tia"].suites == ("dmc",)
    assert owners["dreamerv3-torch"].suites == ("dmc",)
    # every NAME-star is the clean twin of a NAME of the same folder
    for method, owner in owners.items():
        if method.endswith("-star"):
            assert method.removesuffix("-star") in owner.methods


def test_the_registry_imports_no_torch():
    code = ("import sys, sd.baselines as b; b.method_owners(); b.core_names(); "
            "assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True)
