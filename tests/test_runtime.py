"""Process settings (sd/runtime.py): importing the suite changes nothing in the process;
the entry points apply the measured defaults, and `sd train` runs with them and records
them in provenance.json."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

SETTINGS = ("OMP_WAIT_POLICY", "MUJOCO_GL", "PYOPENGL_PLATFORM", "SD_MALLOC_TUNE")


def _clean_env() -> dict:
    return {k: v for k, v in os.environ.items() if k not in SETTINGS}


def test_importing_the_suite_has_no_process_side_effects():
    probe = ("import json, os, sys; before = dict(os.environ); "
             "import sd, sd.agent.train, sd.objective, sd.masks, analysis.pipeline, sd.runtime; "
             "print(json.dumps({'changed': sorted(k for k in set(os.environ) | set(before) "
             "if os.environ.get(k) != before.get(k)), 'applied': sd.runtime._applied}))")
    out = subprocess.run([sys.executable, "-c", probe], env=_clean_env(), capture_output=True,
                         text=True, timeout=300, check=True)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result == {"changed": [], "applied": None}


def test_sd_train_runs_with_the_measured_defaults(tmp_path, long_timeout):
    out = tmp_path / "run"
    argv = ["train", "--task", "dmc/cartpole-swingup", "--method", "dreamer-star", "--size", "tiny",
            "--steps", "40", "--prefill", "20", "--eval-every", "40", "--eval-episodes", "1",
            "--train-ratio", "16",       # a few updates (the default 512 would make 320 here)
            "--render-quality", "fast", "--threads", "1", "--set", "episode_limit=20",
            "--set", "agent.batch_size=2", "--set", "agent.batch_length=8", "--out", str(out)]
    proc = subprocess.run([sys.executable, "-m", "sd.cli", *argv], env=_clean_env(),
                          capture_output=True, text=True, timeout=long_timeout)
    assert proc.returncode == 0, proc.stderr[-2000:]
    process = json.loads((out / "provenance.json").read_text())["process"]
    assert process == {"OMP_WAIT_POLICY": "PASSIVE", "MUJOCO_GL": "egl",
                       "omp_policy_set_before_torch": True, "malloc_tuned": True}
    assert (out / "done").exists()


def test_a_users_choice_wins():
    probe = ("import json, sd.runtime; print(json.dumps(sd.runtime.configure_process()))")
    env = {**_clean_env(), "OMP_WAIT_POLICY": "ACTIVE", "SD_MALLOC_TUNE": "0"}
    out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True,
                         timeout=300, check=True)
    applied = json.loads(out.stdout.strip().splitlines()[-1])
    assert applied["OMP_WAIT_POLICY"] == "ACTIVE" and applied["malloc_tuned"] is False


def test_deterministic_cpu_runs_without_importing_the_compiler():
    # torch.use_deterministic_algorithms imports torch._inductor (2-4 s per training process)
    # for a flag only torch.compile reads; setup_torch sets the same switch without it
    probe = ("import json, sys, torch; from sd.agent.config import make_config; "
             "from sd.agent.run import setup_torch; setup_torch(make_config(size='tiny')); "
             "on = torch.are_deterministic_algorithms_enabled(); "
             "print(json.dumps([on, torch.is_deterministic_algorithms_warn_only_enabled(), "
             "'torch._inductor' in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", probe], env=_clean_env(), capture_output=True,
                         text=True, timeout=300, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == [True, False, False]


def test_bf16_on_a_cpu_without_native_bf16_is_warned_about(tmp_path, monkeypatch, capsys):
    from sd import runtime
    from sd.agent.config import make_config
    from sd.agent.run import setup_torch

    zen3 = tmp_path / "cpuinfo"
    zen3.write_text("processor\t: 0\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse2 avx avx2 fma\n")
    assert runtime.cpu_flags(str(zen3)) == {"fpu", "sse2", "avx", "avx2", "fma"}
    assert runtime.cpu_model(str(zen3)) == "AMD EPYC"
    assert runtime.cpu_flags(str(tmp_path / "missing")) == set()
    assert runtime.cpu_model(str(tmp_path / "missing")) is None
    avx2, amx = {"avx2"}, {"avx2", "avx512f", "amx_bf16"}
    assert "use fp32" in runtime.slow_bf16_warning("cpu", "bf16", avx2)
    assert runtime.slow_bf16_warning("cpu", "bf16", amx) is None
    assert runtime.slow_bf16_warning("cpu", "bf16", {"avx512_bf16"}) is None
    assert runtime.slow_bf16_warning("cpu", "fp32", avx2) is None
    assert runtime.slow_bf16_warning("cuda", "bf16", avx2) is None
    assert runtime.slow_bf16_warning("cpu", "bf16", set()) is None      # flags unknown: no guess

    # what a run prints: one line on stderr, and it goes on
    monkeypatch.setattr(runtime, "cpu_flags", lambda cpuinfo="/proc/cpuinfo": {"avx2"})
    setup_torch(make_config(size="tiny", sets=["agent.precision=bf16"]))
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("warning: --precision bf16")
    setup_torch(make_config(size="tiny"))
    assert capsys.readouterr().err == ""


def test_bench_peak_follows_the_cpu_flags():
    from sd.agent.bench import peak_flops

    xeon, zen3 = {"avx2", "avx512f", "amx_bf16"}, {"avx2", "fma"}
    assert peak_flops("cpu", "fp32", 1, zen3) * 2 == peak_flops("cpu", "fp32", 1, xeon)
    assert peak_flops("cpu", "bf16", 1, xeon) == 16 * peak_flops("cpu", "fp32", 1, xeon)
    assert peak_flops("cpu", "bf16", 1, zen3) == peak_flops("cpu", "fp32", 1, zen3)   # emulated
    assert peak_flops("cpu", "fp32", 2, zen3) == 2 * peak_flops("cpu", "fp32", 1, zen3)
    assert peak_flops("cuda", "fp32", 1, zen3) is None


def test_load_file_module_loads_once_and_leaves_nothing_behind_on_failure(tmp_path):
    import sys

    from sd.runtime import load_file_module

    good = tmp_path / "good.py"
    good.write_text("import dataclasses\n\n@dataclasses.dataclass\nclass Hyper:\n    x: int = 3\n")
    module = load_file_module("sd_test_good_file", good)
    try:
        assert module.Hyper().x == 3                      # dataclasses found their module
        good.write_text("raise RuntimeError('not run again')\n")
        assert load_file_module("sd_test_good_file", good) is module
    finally:
        del sys.modules["sd_test_good_file"]

    bad = tmp_path / "bad.py"
    bad.write_text("raise ValueError('broken file')\n")
    with pytest.raises(ValueError, match="broken file"):
        load_file_module("sd_test_bad_file", bad)
    assert "sd_test_bad_file" not in sys.modules


def test_load_sibling_loads_the_file_beside_the_anchor_under_its_module_name(tmp_path):
    import sys

    from sd.runtime import load_sibling

    (tmp_path / "helper.py").write_text("VALUE = 7\n")
    anchor = tmp_path / "main.py"                 # need not exist: only its folder is used
    try:
        assert load_sibling(anchor, "helper", "sd_test_sibling").VALUE == 7
        assert sys.modules["sd_test_sibling"].__file__ == str(tmp_path / "helper.py")
        other = tmp_path / "other"
        other.mkdir()
        (other / "helper.py").write_text("VALUE = 8\n")       # same module name, another file
        with pytest.raises(ImportError, match="sd_test_sibling"):
            load_sibling(other / "main.py", "helper", "sd_test_sibling")
        with pytest.raises(ImportError, match="'json' is already"):       # a standard-library name
            load_sibling(other / "main.py", "json")
    finally:
        sys.modules.pop("sd_test_sibling", None)


def test_cpu_facts_from_a_cpuinfo(tmp_path):
    from sd.runtime import cpu_facts
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 26\nmodel\t\t: 2\n"
                       "model name\t: AMD EPYC\nflags\t\t: fpu sse4_2 avx avx2 fma avx512f avx512_bf16 x\n")
    assert cpu_facts(str(cpuinfo)) == {
        "model": "AMD EPYC", "vendor": "AuthenticAMD", "family": "26", "model_number": "2",
        "vector_flags": ["sse4_2", "avx", "avx2", "fma", "avx512f", "avx512_bf16"],
        "fast_bf16": ["avx512_bf16"]}


def test_torch_numerics_names_the_kernels():
    import torch
    from sd.runtime import torch_numerics
    facts = torch_numerics()
    assert facts["torch"] == torch.__version__
    assert facts["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert facts["blas"] and ("MKL-DNN" in facts["onednn"] or "oneDNN" in facts["onednn"])
