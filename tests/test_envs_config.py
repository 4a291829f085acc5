"""configs/tasks.yaml validation, geom selectors, and the `sd envs` / `sd bench env` CLI."""
import numpy as np
import pytest

from sd import cli  # noqa: I001  (before mujoco: `import sd` picks the headless GL backend)
import mujoco
from sd.envs import relevance, tasks
from sd.errors import UserError

XML = """
<mujoco>
  <worldbody>
    <geom name="floor" type="plane" size="2 2 .1"/>
    <body name="robot">
      <geom name="torso" type="box" size=".1 .1 .1"/>
      <geom type="sphere" size=".05" pos="0 0 .2"/>
      <body name="arm">
        <geom type="capsule" size=".02 .1"/>
        <body name="screen"><geom type="box" size=".05 .05 .01"/></body>
      </body>
    </body>
    <body name="target"><geom type="sphere" size=".05" rgba="1 0 0 0"/></body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_string(XML)


def test_selectors_resolve_bodies_subtrees_and_exclusions(model):
    index = relevance.GeomIndex(model)
    assert index.select({"bodies": ["robot"]}, "t") == {1, 2}
    assert index.select({"subtrees": ["robot"]}, "t") == {1, 2, 3, 4}
    assert index.select({"subtrees": ["robot"], "exclude_subtrees": ["screen"],
                         "exclude_geoms": ["torso"]}, "t") == {2, 3}
    sets = relevance.resolve(model, {"body": {"bodies": ["robot"]}, "arm": {"subtrees": ["arm"]}},
                             {"geoms": ["floor"]}, "t")
    seg = np.array([[-2, -1, 0, 1, 2, 3, 4, 5]])
    np.testing.assert_array_equal(sets.parts(seg), [[0, 0, 0, 1, 1, 2, 2, 0]])
    np.testing.assert_array_equal(sets.background(seg),
                                  [[False, True, True, False, False, False, False, False]])


@pytest.mark.parametrize("parts, background, match", [
    ({"p": {"geoms": ["nose"]}}, {}, "unknown geom 'nose'; valid: floor, torso"),
    ({"p": {"bodies": ["leg"]}}, {}, "unknown body 'leg'"),
    ({"p": {"geoms": ["torso"]}}, {"geoms": ["torso"]}, "both background and relevant"),
    ({"a": {"subtrees": ["robot"]}, "b": {"bodies": ["arm"]}}, {}, "belongs to one part"),
    ({"p": {"bodies": ["target"]}}, {}, "selects no drawn geom"),   # alpha 0: never drawn
])
def test_bad_selectors_are_user_errors(model, parts, background, match):
    with pytest.raises(UserError, match=match):
        relevance.resolve(model, parts, background, "task t")


def _table(tmp_path, text):
    path = tmp_path / "tasks.yaml"
    path.write_text(text)
    return str(path)


ENTRY = """
dmc/x:
  suite: dmc
  env: cartpole/swingup
  camera: 0
  orientation: none
  episode_env_steps: 1000
  reward: dense
  background: {}
  relevance:
    default:
      cart: {geoms: [cart]}
"""


def test_task_table_parses_and_adds_sparse_variants(tmp_path):
    text = ENTRY + ENTRY.replace("dmc/x", "metaworld/y").replace("suite: dmc",
                                                                 "suite: metaworld") \
        + "  sparse_variant: true\n"
    table = tasks.load_tasks(_table(tmp_path, text))
    assert sorted(table) == ["dmc/x", "metaworld/y", "metaworld/y-sparse"]
    assert table["metaworld/y-sparse"].reward == "sparse"
    assert table["metaworld/y"].reward == "dense"


@pytest.mark.parametrize("edit, match", [
    (("suite: dmc", "suite: gym"), "unknown suite in"),
    (("reward: dense", "reward: shaped"), "valid: dense, sparse"),
    (("  camera: 0\n", ""), "missing fields"),
    (("    default:", "    main:"), "'default' variant"),
    (("{geoms: [cart]}", "{geom: [cart]}"), "unknown selector key"),
    (("orientation: none", "orientation: mirror"), "valid: flipud, none, rot180"),
    (("episode_env_steps: 1000", "episode_env_steps: -5"), "positive integer"),
])
def test_malformed_task_table_is_a_user_error(tmp_path, edit, match):
    with pytest.raises(UserError, match=match):
        tasks.load_tasks(_table(tmp_path, ENTRY.replace(*edit)))


def test_shipped_table_covers_every_task_with_a_default_variant():
    table = tasks.load_tasks()
    assert all("default" in spec.relevance for spec in table.values())
    assert "with-ground" in table["dmc/cheetah-run"].relevance
    assert table["dmc/reacher-easy"].background["geoms"][0] == "ground"


def test_cli_list_and_bad_task(capsys):
    assert cli.main(["envs", "list"]) == 0
    out = capsys.readouterr().out
    assert "dmc/cartpole-swingup" in out and "metaworld/door-open-sparse" in out
    assert cli.main(["envs", "preview", "--task", "dmc/nope", "--out", "x.png"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown task 'dmc/nope'" in err and "dmc/walker-run" in err


def test_cli_preview_writes_a_grid(tmp_path, monkeypatch, capsys):
    from PIL import Image

    monkeypatch.setenv("SD_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "p.png"
    assert cli.main(["envs", "preview", "--task", "dmc/reacher-easy", "--out", str(out),
                     "--steps", "2", "--quality", "fast", "--scale", "2"]) == 0
    image = np.asarray(Image.open(out).convert("RGB"))
    assert image.shape[0] > 2 * 128 and image.shape[1] > 5 * 128      # 2 rows x 5 columns
    assert image.std() > 20
    assert cli.main(["envs", "preview", "--task", "dmc/reacher-easy",
                     "--out", str(tmp_path / "p.jpg")]) == 2


def test_cli_bench_env_quick(tmp_path, monkeypatch, capsys):
    import json

    monkeypatch.setenv("SD_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "bench.json"
    assert cli.main(["bench", "env", "--tasks", "dmc/cartpole-swingup", "--qualities", "fast",
                     "--steps", "3", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "ratio" in text and "load average" in text
    rows = json.loads(out.read_text())["rows"]
    assert [r["mode"] for r in rows] == ["clean", "distracted", "distracted+mask"]
    assert all(r["steps_per_s"] > 0 and r["ratio"] > 0 for r in rows)
    assert cli.main(["bench", "env", "--modes", "dirty"]) == 2
