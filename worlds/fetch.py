"""Fetch, in numbers: the joints, dimensions and stances of the robot that worlds/ and skills/ both read.

Why one module: these numbers were written out in several places (the gripper in skills/, the base joints
and the tucked arm in both worlds/env.py and skills/robot.py, the stand-off in both worlds/generator.py
and skills/approach.py, the head's tilt range in worlds/explore.py and skills/camera.py). They live in
worlds/ because worlds/ is the lowest layer that needs them (the env builds the robot, the generator places
objects within its reach) and skills/ imports worlds/. Plain numbers only: episode selection (the
orchestrator) reads the gripper's opening without pulling in SAPIEN.
"""

# -- base ---------------------------------------------------------------------------------------------------
BASE_JOINTS = ("root_x_axis_joint", "root_y_axis_joint", "root_z_rotation_joint")
BASE_BODY_RADIUS = 0.28  # metres: the round base itself (worlds.floorplan.BASE_RADIUS adds a turning margin)
# Where the base stands to work at a piece of furniture: the generator puts objects within reach of such a
# spot, skills/approach.py drives there.
STANDOFF = 0.36  # metres from the furniture edge to the base centre
STANDOFF_RADIUS = 0.31  # metres of floor the base needs around it at the stand-off

# -- arm ----------------------------------------------------------------------------------------------------
ARM_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "upperarm_roll_joint", "elbow_flex_joint",
              "forearm_roll_joint", "wrist_flex_joint", "wrist_roll_joint")
# Fetch's standard "tucked" arm (ARM_JOINTS order): folded beside the torso, out of the head camera's view.
TUCKED = (1.32, 1.40, -0.2, 1.72, 0.0, 1.66, 0.0)
SHOULDER_FORWARD = 0.03  # metres: shoulder_pan_link ahead of the base centre

# -- head ---------------------------------------------------------------------------------------------------
HEAD_TILT_LIMITS = (-0.76, 1.45)  # head_tilt_joint's range (radians, down positive)

# -- hand and gripper ---------------------------------------------------------------------------------------
FINGER_TIP = 0.031  # metres: finger tips below gripper_link's origin for a top-down grasp
PALM = 0.030  # metres: palm above gripper_link's origin
MAX_OPENING = 0.097  # metres: widest object the fingers close around
FULLY_OPEN = 0.1  # metres between the fingers when open
TIP_CLEAR = 0.006  # metres a top-down grasp keeps the finger tips over what it must not touch below
# Metres each finger may be aimed at, closed to open (the env's gripper controller: -1..+1 maps onto it).
# Aimed past closed, a finger stopped by the object pushes with the drive's stiffness times the overshoot.
FINGER_TARGETS = (-0.04, 0.05)
# A flat object too wide for the fingers (a book lying on a table) is pinched across its thickness once slid out
# over its support's edge (skills/edge_pinch.py): up to this thin, so that the open fingers pass it with room.
FLAT_MAX = 0.06
