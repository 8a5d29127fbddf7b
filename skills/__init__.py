"""Manipulation skills for Fetch in a FetchCarryHome world: navigate, grasp, place (each a plugin role).

What the skills are given (plugins/roles/skills.py): the navigator a base pose; the grasper and the placer a
`Sighting` of the selected image (its record without ground truth, depth and camera pose, the pixel the user
points at) and the live robot. The `perception` grasper and placer (the defaults) act on that alone; the
`oracle-*` ones read simulator ground truth and are kept to measure the gap (bench/skills.py). Whether the
right object ended on the right receptacle is scored afterwards from ground truth (`scoring`).

Modules:
- `robot`: the per-World handle every skill steps the simulator through (pd_joint_pos arm, base velocity,
  torso and head hold, gripper, kinematic attachment, carry/look/unfold poses).
- `navigation`: A* on the robot map's floor grid + base velocity control (`planar`), and `teleport`;
  `drive()` is shared with the grasper and placer for their final approach.
- `approach`: stand-off poses in front of furniture, top-down grasp frames, the furniture under a point (the
  map), object extents from the simulator (oracles only).
- `perception`: pure-numpy geometry: depth -> points, object segments, a cloud -> a grasp, the support plane
  and free spots on it.
- `camera`: the selected image and the live head camera as one `View` (RGB, depth, intrinsics, pose).
- `perception_grasping`: grasper `perception`; `perception_placing`: placer `perception`; `edge_pinch`: the
  geometry of taking a flat object too wide for the fingers (a book) by its edge, and of putting it down so.
- `grasping`: oracle graspers `oracle-mplib` and `kinematic-attach`, and the grasp motion all graspers share;
  `placing`: placer `oracle-surface`; `oracle`: which entity a sighting shows, from the ground-truth mask.
- `scoring`: grasp and place judged from ground truth after the fact ("wrong object").
- `gripper`: the gripper's opening and the fingers' aim range, readable without the simulator (episode
  selection asks `WorldObject.fits` with the opening; the env builds the finger controller with the range).
- `planning_urdf`: the Fetch URDF prepared for mplib, cached on disk; `motion`: mplib planning over it.
- `episode`: navigate -> grasp -> navigate -> place from sightings, scored (benchmark and slow tests).
- `plugin`: registration of the built-ins (imports the rest lazily).

Who approaches the furniture: the navigator brings the base to the selected image's pose; the grasper and
placer then drive to a stand-off in front of their furniture with the navigator that ran last
(`Robot.approach`), via a lead point where the base turns in open floor.
"""
