"""sd.envs on the real simulators: masks, distraction, seeding, rewards, episode limits.

Fast render quality and few steps keep this file quick; every base task is covered by the
mask / never-overwritten / determinism test.
"""
import json
import warnings

import numpy as np
import pytest

import sd.envs
from sd.envs import tasks as task_table
from sd.errors import UserError

BASE_TASKS = [t for t in sd.envs.TASKS
              if not (t.startswith("metaworld/") and t.endswith("-sparse"))]
# Plausible GT-mask area (fraction of the 64x64 frame) per suite: the agent plus its objects.
AREA = {"dmc": (0.004, 0.35), "metaworld": (0.03, 0.6)}


@pytest.fixture(autouse=True)
def _video_cache(tmp_path_factory, monkeypatch):
    # Keep decoded-video caches out of the user's home; one folder for the whole session.
    monkeypatch.setenv("SD_CACHE_DIR", str(tmp_path_factory.getbasetemp() / "sd-cache"))


def test_task_names():
    assert sd.envs.TASKS == sorted(sd.envs.TASKS)
    assert len(BASE_TASKS) == 12
    for name in ["dmc/cartpole-swingup", "dmc/cartpole-swingup-sparse", "dmc/cheetah-run",
                 "dmc/hopper-stand", "dmc/reacher-easy", "dmc/walker-run",
                 "metaworld/coffee-button", "metaworld/drawer-close", "metaworld/handle-press",
                 "metaworld/button-press-topdown", "metaworld/door-open",
                 "metaworld/drawer-open", "metaworld/drawer-open-sparse"]:
        assert name in sd.envs.TASKS


@pytest.mark.parametrize("kwargs, needle", [
    ({"task": "dmc/cartpole-swing"}, "dmc/cartpole-swingup"),
    ({"task": "dmc/cheetah-run", "relevance": "with-floor"}, "with-ground"),
    ({"task": "dmc/cheetah-run", "split": "val"}, "test, train"),
    ({"task": "dmc/cheetah-run", "render_quality": "best"}, "default, fast"),
    ({"task": "dmc/cheetah-run", "compositor": "chroma"}, "colorkey, segmentation"),
])
def test_bad_arguments_give_one_line_errors(kwargs, needle):
    kwargs = dict(kwargs)
    task = kwargs.pop("task")
    with pytest.raises(UserError) as err:
        sd.envs.make(task, **kwargs)
    message = str(err.value)
    assert "\n" not in message and needle in message
    bad = next(iter(kwargs.values()), task)
    assert repr(bad) in message


def _rollout(env, seed, actions):
    obs, info = env.reset(seed=seed)
    frames, infos = [obs], [info]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        assert not terminated and not truncated
        frames.append(obs)
        infos.append(info)
    return frames, infos


@pytest.mark.parametrize("task", BASE_TASKS)
def test_masks_distraction_and_seeding(task):
    suite = task.split("/")[0]
    distracted = sd.envs.make(task, distracted=True, seed=3, render_quality="fast")
    clean = sd.envs.make(task, distracted=False, seed=3, render_quality="fast")
    try:
        rng = np.random.default_rng(0)
        actions = rng.uniform(-1, 1, (3,) + distracted.action_space.shape).astype(np.float32)
        frames_d, infos_d = _rollout(distracted, 11, actions)
        frames_c, _ = _rollout(clean, 11, actions)
        n_parts = len(distracted.part_names)
        background_differs = 0
        for od, oc in zip(frames_d, frames_c):
            assert distracted.observation_space.contains(od)
            assert od["image"].shape == (64, 64, 3) and od["image"].dtype == np.uint8
            assert od["mask"].dtype == bool and od["parts"].dtype == np.uint8
            np.testing.assert_array_equal(od["mask"], od["parts"] > 0)
            assert od["parts"].max() <= n_parts
            # same seed and actions: same state, so the same mask in both envs ...
            np.testing.assert_array_equal(od["mask"], oc["mask"])
            np.testing.assert_array_equal(od["parts"], oc["parts"])
            # ... and relevant pixels are never overwritten by the video
            m = od["mask"]
            np.testing.assert_array_equal(od["image"][m], oc["image"][m])
            lo, hi = AREA[suite]
            assert lo < m.mean() < hi, f"mask area {m.mean():.4f} outside ({lo}, {hi})"
            background_differs += int((od["image"] != oc["image"]).any(-1).mean() > 0.1)
        assert background_differs == len(frames_d)      # the video shows in every frame
        assert all(i["video"] == infos_d[0]["video"] for i in infos_d)   # one clip per episode
        # several parts visible over the rollout (not one blob)
        assert len(np.unique(np.concatenate([f["parts"].ravel() for f in frames_d]))) >= 3
        # reset(seed) reproduces the episode exactly, video and start frame included
        again, infos_again = _rollout(distracted, 11, actions)
        for a, b in zip(frames_d, again):
            for key in a:
                np.testing.assert_array_equal(a[key], b[key])
        assert [i["video_frame"] for i in infos_d] == [i["video_frame"] for i in infos_again]
    finally:
        distracted.close()
        clean.close()


SAWYER = {"right_arm_base_link", "right_l0", "right_l1", "right_l2", "right_l3", "right_l4",
          "right_l5", "right_l6", "right_hand", "leftpad", "rightpad"}
# Hand-written from the paper's choice (agent body + the objects it acts on), not from the
# selectors in configs/tasks.yaml: task -> (labels that must show inside the GT mask in some
# frame, labels that must show in some frame but never inside it). A label is the body a
# pixel's geom belongs to, or "world/<geom>" for geoms on the world body; "-1" is the skybox.
_DMC_BG = {"-1"}
GEOM_TRUTH = {
    "dmc/cartpole-swingup": ({"cart", "pole_1"}, _DMC_BG | {"world/floor"}),
    "dmc/cartpole-swingup-sparse": ({"cart", "pole_1"}, _DMC_BG | {"world/floor"}),
    "dmc/cheetah-run": ({"torso", "bthigh", "bshin", "bfoot", "fthigh", "fshin", "ffoot"},
                        _DMC_BG | {"world/ground"}),
    "dmc/hopper-stand": ({"torso", "pelvis", "thigh", "calf", "foot"}, _DMC_BG | {"world/floor"}),
    "dmc/reacher-easy": ({"world/root", "arm", "hand", "finger", "world/target"},
                         {"world/ground", "world/wall_x", "world/wall_y", "world/wall_neg_x",
                          "world/wall_neg_y"}),
    "dmc/walker-run": ({"torso", "right_thigh", "right_leg", "right_foot", "left_thigh",
                        "left_leg", "left_foot"}, _DMC_BG | {"world/floor"}),
    "metaworld/button-press-topdown": (SAWYER | {"buttonbox", "button"}, set()),
    "metaworld/coffee-button": (SAWYER | {"cm_link", "cmbutton", "mug"}, set()),
    "metaworld/door-open": (SAWYER | {"door_link", "doorlockB"}, set()),
    "metaworld/drawer-close": (SAWYER | {"drawercase_link", "drawer_link"}, set()),
    "metaworld/drawer-open": (SAWYER | {"drawercase_link", "drawer_link"}, set()),
    "metaworld/handle-press": (SAWYER | {"hdlprs", "handle_link"}, set()),
}
# floor, table, the table's walls, the Sawyer's pedestal and head screen: never relevant
_METAWORLD_NOT = {"world/floor", "tablelink", "RetainingWall", "pedestal", "head"}
# may be inside the mask without having to show: the Sawyer's palm body is a pixel or two
# at 64 x 64, often hidden by the fingers
MAY_SHOW = {"metaworld": {"hand"}, "dmc": set()}


@pytest.mark.parametrize("task", BASE_TASKS)
def test_gt_mask_is_exactly_the_relevant_geoms(task):
    """The GT mask, checked against MuJoCo's own segmentation: a pixel is in the mask iff its
    geom belongs to a hand-listed relevant body; floor, walls, table, skybox never are; every
    listed body and every part of configs/tasks.yaml shows in some frame."""
    import mujoco

    suite = task.split("/")[0]
    relevant, not_relevant = GEOM_TRUTH[task]
    if suite == "metaworld":
        not_relevant = not_relevant | _METAWORLD_NOT
    allowed = relevant | MAY_SHOW[suite]
    env = sd.envs.make(task, distracted=False, seed=3, render_quality="fast", action_repeat=4)
    try:
        model = env.simulator.model

        def label(geom):
            if geom < 0:
                return str(geom)
            body = int(model.geom_bodyid[geom])
            if body == 0:
                return "world/" + (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, geom) or f"#{geom}")
            return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body)

        rng = np.random.default_rng(0)
        obs, _ = env.reset(seed=11)
        inside, outside, parts = set(), set(), set()
        for _ in range(10):
            seg = env._renderer.segmentation()                     # of the frame just observed
            names = {int(g): label(int(g)) for g in np.unique(seg)}
            labels = np.vectorize(names.get, otypes=[object])(seg)
            expected = np.isin(labels, list(allowed))
            np.testing.assert_array_equal(obs["mask"], expected)
            inside |= set(labels[obs["mask"]])
            outside |= set(labels[~obs["mask"]])
            parts |= set(np.unique(obs["parts"]).tolist())
            obs, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape))
        assert relevant <= inside, f"never in the mask: {sorted(relevant - inside)}"
        assert not inside & not_relevant
        assert not_relevant <= outside, f"never seen: {sorted(not_relevant - outside)}"
        assert parts == set(range(len(env.part_names) + 1))       # every part, and background
    finally:
        env.close()


def test_new_seed_changes_initial_state_and_video():
    env = sd.envs.make("dmc/reacher-easy", seed=0, render_quality="fast")
    try:
        starts = set()
        for seed in range(6):
            obs, info = env.reset(seed=seed)
            starts.add((obs["image"].tobytes(), info["video"], info["video_frame"]))
        assert len(starts) == 6
        # consecutive resets without a seed draw new episodes too
        a, _ = env.reset()
        b, _ = env.reset()
        assert not np.array_equal(a["mask"], b["mask"])      # reacher target moves
    finally:
        env.close()


def test_video_advances_one_frame_per_env_step():
    env = sd.envs.make("dmc/cartpole-swingup", seed=1, render_quality="fast", action_repeat=3)
    try:
        obs, info = env.reset()
        library = env._video.library
        clip = library.frames(library.ids.index(info["video"]))
        for _ in range(4):
            before = info["video_frame"]
            obs, _, _, _, info = env.step(env.action_space.sample())
            assert info["video_frame"] == (before + 3) % len(clip)
            # background pixels are exactly that video frame
            shown = ~obs["mask"] & (obs["image"] == clip[info["video_frame"]]).all(-1)
            assert shown.mean() > 0.4
    finally:
        env.close()


def test_colorkey_compositor_replaces_blue_dominant_pixels():
    from sd.envs.distraction import colorkey_mask

    key = sd.envs.make("dmc/cheetah-run", seed=2, render_quality="fast", compositor="colorkey")
    clean = sd.envs.make("dmc/cheetah-run", seed=2, render_quality="fast", distracted=False)
    try:
        od, info = key.reset()
        oc, _ = clean.reset()
        blue = colorkey_mask(oc["image"])
        assert 0.3 < blue.mean() < 1.0                       # the DMC sky and floor are blue
        np.testing.assert_array_equal(od["image"][~blue], oc["image"][~blue])
        library = key._video.library
        frame = library.frames(library.ids.index(info["video"]))[info["video_frame"]]
        np.testing.assert_array_equal(od["image"][blue], frame[blue])
    finally:
        key.close()
        clean.close()


def test_segmentation_render_only_when_needed(monkeypatch):
    from sd.envs.render import SceneRenderer

    calls = []
    original = SceneRenderer.segmentation
    monkeypatch.setattr(SceneRenderer, "segmentation",
                        lambda self: calls.append(1) or original(self))
    for kwargs, per_frame, keys in [
        ({"distracted": False, "with_mask": False}, 0, {"image"}),
        ({"distracted": True, "compositor": "colorkey", "with_mask": False}, 0, {"image"}),
        ({"distracted": True, "with_mask": False}, 1, {"image"}),
        ({"distracted": True, "with_mask": True}, 1, {"image", "mask", "parts"}),
    ]:
        env = sd.envs.make("dmc/cartpole-swingup", render_quality="fast", **kwargs)
        try:
            calls.clear()
            obs, _ = env.reset()
            env.step(env.action_space.sample())
            assert len(calls) == 2 * per_frame, kwargs
            assert set(obs) == keys == set(env.observation_space.spaces)
        finally:
            env.close()


def test_relevance_variant_with_ground():
    base = sd.envs.make("dmc/cheetah-run", distracted=False, render_quality="fast")
    ground = sd.envs.make("dmc/cheetah-run", distracted=False, render_quality="fast",
                          relevance="with-ground")
    try:
        ob, _ = base.reset(seed=0)
        og, _ = ground.reset(seed=0)
        assert ground.part_names == base.part_names + ("ground",)
        assert (og["mask"] >= ob["mask"]).all()                  # a superset
        assert og["mask"].mean() > ob["mask"].mean() + 0.05       # the plate is big
        assert (og["parts"] == len(ground.part_names)).any()
        assert ground.spec_info["relevance"] == "with-ground"
    finally:
        base.close()
        ground.close()


def test_default_quality_matches_stock_dmc_render():
    env = sd.envs.make("dmc/cartpole-swingup", distracted=False, with_mask=False)
    fast = sd.envs.make("dmc/cartpole-swingup", distracted=False, with_mask=False,
                        render_quality="fast")
    try:
        obs, info = env.reset(seed=5)
        assert info["render_quality"] == "default"
        stock = env.simulator.stock_render()             # dm_control's physics.render
        np.testing.assert_array_equal(obs["image"], stock)
        obs_fast, _ = fast.reset(seed=5)
        assert not np.array_equal(obs_fast["image"], obs["image"])   # no shadows
    finally:
        env.close()
        fast.close()


@pytest.mark.slow
def test_default_quality_matches_stock_metaworld_render_turned_upright():
    env = sd.envs.make("metaworld/handle-press", distracted=False, with_mask=False)
    try:
        obs, _ = env.reset(seed=0)
        stock = env.simulator.stock_render()             # Meta-World's own renderer
        np.testing.assert_array_equal(obs["image"], stock[::-1, ::-1])
    finally:
        env.close()


def test_metaworld_image_is_upright():
    # corner3 looks down with world-up pointing image-down; rot180 must undo that: the
    # robot's pedestal top (high) must appear above the pedestal feet (low) in the image.
    import mujoco

    env = sd.envs.make("metaworld/drawer-open", distracted=False, render_quality="fast")
    try:
        env.reset(seed=0)
        model, data = env.simulator.model, env.simulator.data
        cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "corner3")
        up_in_camera = data.cam_xmat[cam].reshape(3, 3)[:, 1]   # camera y axis in world
        assert up_in_camera[2] < 0                               # stock: world-up = image-down
        seg = env._renderer.segmentation()
        rows = {}
        for body in ("pedestal_feet", "right_l0"):
            b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
            on_body = (seg >= 0) & (model.geom_bodyid[np.clip(seg, 0, None)] == b)
            rows[body] = np.nonzero(on_body)[0].mean()
        assert rows["right_l0"] < rows["pedestal_feet"]         # higher link is higher up
    finally:
        env.close()


def test_sparse_metaworld_reward_is_the_success_flag():
    from metaworld.policies import SawyerDrawerCloseV3Policy

    env = sd.envs.make("metaworld/drawer-close-sparse", distracted=False, with_mask=False,
                       render_quality="fast", image_size=16)
    try:
        policy = SawyerDrawerCloseV3Policy()
        env.reset(seed=1)
        successes = 0
        for _ in range(60):
            with warnings.catch_warnings():      # "constants may be too high" chatter
                warnings.simplefilter("ignore")
                action = policy.get_action(env.simulator.state)
            _, reward, terminated, _, info = env.step(action)
            assert reward == float(info["success"])
            assert isinstance(info["success"], bool) and not terminated
            successes += info["success"]
            assert info["dense_reward"] >= 0
        assert successes > 5            # the scripted policy closes the drawer
        # each reset draws one of MT1's goal/object configurations, as the benchmark does
        drawer_positions = set()
        for seed in (1, 2, 3):
            env.reset(seed=seed)
            drawer_positions.add(tuple(np.round(env.simulator.state[4:7], 4)))
        assert len(drawer_positions) >= 2
    finally:
        env.close()


@pytest.mark.parametrize("task, repeat, decisions", [
    ("dmc/cartpole-swingup", 2, 500),
    ("metaworld/door-open", 10, 50),
])
def test_time_limit_is_truncation(task, repeat, decisions):
    env = sd.envs.make(task, distracted=False, with_mask=False, render_quality="fast",
                       image_size=16, action_repeat=repeat)
    try:
        env.reset(seed=0)
        zero = np.zeros(env.action_space.shape, np.float32)
        for i in range(decisions):
            _, _, terminated, truncated, info = env.step(zero)
            assert not terminated
            assert truncated == (i == decisions - 1)
        assert info["env_steps"] == env.spec_info["episode_env_steps"]
        assert env.spec_info["episode_agent_steps"] == decisions
        with pytest.raises(RuntimeError):
            env.step(zero)
    finally:
        env.close()


@pytest.mark.parametrize("task, env_steps, agent_steps, step_through", [
    ("dmc/cheetah-run", 1000, 500, True),              # the paper: DMC 1000 env steps ...
    # ... Meta-World 500, action repeat 2 (stepping Meta-World is slow; its time limit is
    # stepped through in test_time_limit_is_truncation)
    ("metaworld/drawer-open-sparse", 500, 250, False),
])
def test_episode_lengths_at_default_repeat(task, env_steps, agent_steps, step_through):
    """The env's own episode, stepped to its end at the default action repeat."""
    assert task_table.get_task(task).episode_env_steps == env_steps
    env = sd.envs.make(task, distracted=False, with_mask=False, render_quality="fast",
                       image_size=8)
    try:
        assert env.action_repeat == 2 and env.spec_info["episode_agent_steps"] == agent_steps
        assert env.episode_env_steps == env_steps
        if not step_through:
            return
        env.reset(seed=0)
        zero = np.zeros(env.action_space.shape, np.float32)
        decisions, done = 0, False
        while not done:
            _, _, terminated, truncated, info = env.step(zero)
            decisions += 1
            done = terminated or truncated
        assert not terminated and decisions == agent_steps and info["env_steps"] == env_steps
    finally:
        env.close()


def test_action_handling_and_spec_info():
    env = sd.envs.make("dmc/hopper-stand", render_quality="fast", split="test")
    try:
        assert env.action_space.low.min() == -1 and env.action_space.high.max() == 1
        env.reset(seed=0)
        env.step(np.full(env.action_space.shape, 7.0))      # clipped, not an error
        with pytest.raises(ValueError):
            env.step(np.zeros(env.action_space.shape[0] + 1))
        info = env.spec_info
        for key in ("task", "distracted", "split", "render_quality", "relevance", "compositor",
                    "videos", "episode_env_steps", "action_repeat"):
            assert key in info
        assert info["split"] == "test" and "test" in info["videos"]
        json.dumps(info)                                   # recordable in run configs
    finally:
        env.close()
