# Task table for sd.envs: which simulator task a name means, what its camera sees, which
# geoms are task-relevant (the ground-truth mask) and which count as background (replaced
# by a video in the distracted env). Task-relevance is domain knowledge, so it lives here
# for the user to edit; `sd envs preview --task T --out F.png` shows the effect.
#
# Fields of a task entry:
#   suite              dmc | metaworld
#   env                dmc: DOMAIN/TASK of dm_control.suite; metaworld: the v3 env name
#   camera             camera id (int) or name the observation is rendered from
#   orientation        none | rot180 | flipud: turn the rendered frame (and its segmentation)
#                      so that it looks right. Meta-World's corner3 camera has world-up
#                      pointing image-down; rot180 turns it upright without mirroring
#                      (flipud is what mujoco-py era Meta-World v2 code returned: upright but
#                      mirrored left-right). DMC cameras are upright already.
#   episode_env_steps  time limit in simulator steps; reaching it is truncation, never
#                      termination (DMC 1000, Meta-World 500)
#   reward             dense | sparse. Meta-World sparse: 1 on every agent step (action repeat
#                      block) in which the env reported success on any of its env steps,
#                      else 0, so an episode scores at most 250 at action repeat 2 as in the
#                      paper. DMC sparse tasks (cartpole-swingup-sparse) are DMC's own tasks.
#   sparse_variant     metaworld only: also register NAME-sparse with reward: sparse
#   background         geom selector (see below) of geoms replaced by the video besides the
#                      pixels where nothing is drawn (the skybox, segmentation id -1), which
#                      are always background. Must not overlap a relevant part.
#   relevance          VARIANT -> PART -> geom selector. Each part gets its own id k >= 1 in
#                      obs["parts"] (in the order written; a mask corruptor may drop whole
#                      parts); obs["mask"] is the union. Every task has a `default` variant;
#                      `make(..., relevance=VARIANT)` picks another.
#
# A geom selector is a mapping with any of these lists; geoms are resolved on the compiled
# MuJoCo model when the env is built (Meta-World geoms are mostly unnamed, so they are
# reached through their bodies):
#   geoms              geom names
#   bodies             body names: the geoms attached directly to those bodies
#   subtrees           body names: the geoms of those bodies and all their descendants
#   exclude_geoms / exclude_bodies / exclude_subtrees   removed from the above
# Geoms the default renderer never draws (groups 3-5, e.g. Meta-World collision geoms,
# or alpha 0) may be selected but never appear in a mask.
#
# Defaults (the paper's choice): the agent's body and the objects/targets it acts on are
# relevant; floor, skybox, walls, rails and decoration are not. The ground plate stays
# visible in the distracted DMC env (only the skybox is replaced), as in the paper, except
# for reacher, whose top-down camera sees no skybox: there the arena floor and its low walls
# are the background. Meta-World's corner3 view sees no skybox either: floor, table top and
# the table's retaining walls are the background (the scene then looks like the paper's
# distracted Meta-World, the robot and the task object over a moving video); the robot's
# pedestal, torso, head and controller box are neither relevant nor background.

# Blocks reused below through YAML anchors (keys starting with "_" are not tasks).
_shared:
  sawyer_arm: &sawyer_arm
    subtrees: [right_arm_base_link]
    exclude_subtrees: [head, right_hand]        # head: the Sawyer's screen, decoration
  sawyer_gripper: &sawyer_gripper
    subtrees: [right_hand]
  metaworld_background: &metaworld_background
    geoms: [floor]
    subtrees: [tablelink, RetainingWall]
  dmc: &dmc
    suite: dmc
    camera: 0
    orientation: none
    episode_env_steps: 1000
    reward: dense
    background: {}
  metaworld: &metaworld
    suite: metaworld
    camera: corner3
    orientation: rot180
    episode_env_steps: 500
    reward: dense
    sparse_variant: true
    background: *metaworld_background

dmc/cartpole-swingup:
  <<: *dmc
  env: cartpole/swingup
  relevance: &cartpole_relevance
    default:
      cart: {geoms: [cart]}
      pole: {subtrees: [pole_1]}

dmc/cartpole-swingup-sparse:
  <<: *dmc
  env: cartpole/swingup_sparse
  relevance: *cartpole_relevance

dmc/cheetah-run:
  <<: *dmc
  env: cheetah/run
  relevance:
    default: &cheetah_body
      torso: {bodies: [torso]}                  # torso and head
      bthigh: {bodies: [bthigh]}
      bshin: {bodies: [bshin]}
      bfoot: {bodies: [bfoot]}
      fthigh: {bodies: [fthigh]}
      fshin: {bodies: [fshin]}
      ffoot: {bodies: [ffoot]}
    # The paper's prior-knowledge ablation: the ground plate matters for contact dynamics.
    with-ground:
      <<: *cheetah_body
      ground: {geoms: [ground]}

dmc/hopper-stand:
  <<: *dmc
  env: hopper/stand
  relevance:
    default: &hopper_body
      torso: {bodies: [torso]}                  # torso and nose
      pelvis: {bodies: [pelvis]}
      thigh: {bodies: [thigh]}
      calf: {bodies: [calf]}
      foot: {bodies: [foot]}
    with-ground:
      <<: *hopper_body
      ground: {geoms: [floor]}

dmc/reacher-easy:
  <<: *dmc
  env: reacher/easy
  background:
    geoms: [ground, wall_x, wall_y, wall_neg_x, wall_neg_y]
  relevance:
    default:
      arm: {geoms: [root, arm]}                 # root: the fixed shoulder cylinder
      hand: {bodies: [hand]}
      finger: {bodies: [finger]}
      target: {geoms: [target]}

dmc/walker-run:
  <<: *dmc
  env: walker/run
  relevance:
    default: &walker_body
      torso: {bodies: [torso]}
      right_thigh: {bodies: [right_thigh]}
      right_leg: {bodies: [right_leg]}
      right_foot: {bodies: [right_foot]}
      left_thigh: {bodies: [left_thigh]}
      left_leg: {bodies: [left_leg]}
      left_foot: {bodies: [left_foot]}
    with-ground:
      <<: *walker_body
      ground: {geoms: [floor]}

metaworld/coffee-button:
  <<: *metaworld
  env: coffee-button-v3
  relevance:
    default:
      arm: *sawyer_arm
      gripper: *sawyer_gripper
      coffee_machine: {subtrees: [coffee_machine], exclude_subtrees: [cmbutton]}
      button: {subtrees: [cmbutton]}
      mug: {subtrees: [obj]}

metaworld/drawer-close:
  <<: *metaworld
  env: drawer-close-v3
  relevance: &drawer_relevance
    default:
      arm: *sawyer_arm
      gripper: *sawyer_gripper
      drawer_case: {subtrees: [drawer], exclude_subtrees: [drawer_link]}
      drawer: {subtrees: [drawer_link]}

metaworld/drawer-open:
  <<: *metaworld
  env: drawer-open-v3
  relevance: *drawer_relevance

metaworld/handle-press:
  <<: *metaworld
  env: handle-press-v3
  relevance:
    default:
      arm: *sawyer_arm
      gripper: *sawyer_gripper
      handle_box: {subtrees: [box], exclude_subtrees: [handle_link]}
      handle: {subtrees: [handle_link]}

metaworld/button-press-topdown:
  <<: *metaworld
  env: button-press-topdown-v3
  relevance:
    default:
      arm: *sawyer_arm
      gripper: *sawyer_gripper
      button_box: {subtrees: [box], exclude_subtrees: [button]}
      button: {subtrees: [button]}

metaworld/door-open:
  <<: *metaworld
  env: door-open-v3
  relevance:
    default:
      arm: *sawyer_arm
      gripper: *sawyer_gripper
      door_frame: {subtrees: [door], exclude_subtrees: [door_link]}
      door: {subtrees: [door_link]}
