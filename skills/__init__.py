"""Manipulation skills for Fetch in a FetchCarryHome world: navigate, grasp, place (each a plugin role).

Modules:
- `robot`: the per-World handle every skill steps the simulator through (pd_joint_pos arm, base velocity,
  torso hold, gripper, kinematic attachment, carry/unfold poses).
- `navigation`: A* on the floor plan's occupancy grid + base velocity control (`planar`), and `teleport`;
  `drive()` is shared with the grasper and placer for their final approach.
- `approach`: stand-off poses in front of furniture, grasp frames, object extents from the simulator.
- `gripper`: the gripper's opening, readable without the simulator (episode selection skips wider targets).
- `planning_urdf`: the Fetch URDF prepared for mplib, cached on disk; `motion`: mplib planning over it.
- `grasping`: graspers `mplib` and `kinematic-attach`; `placing`: placer `surface`.
- `episode`: navigate -> grasp -> navigate -> place with ground-truth goals (benchmark and slow tests).
- `plugin`: registration of the built-ins (imports the rest lazily).

Who approaches the furniture: the navigator brings the base to the selected image's pose; the grasper and
placer then drive to a stand-off in front of their receptacle with the navigator that ran last
(`Robot.approach`), via a lead point where the base turns in open floor.
"""
