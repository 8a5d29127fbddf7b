"""Fetch's parallel gripper, as numbers other packages may read without importing the simulator.

Why a module of its own: episode selection (the orchestrator) skips instructions whose target no gripper
opening could span, and it must not pull in SAPIEN to learn one number.
"""

MAX_OPENING = 0.097  # metres: widest object the fingers close around
FULLY_OPEN = 0.1  # metres between the fingers when open
TIP_CLEAR = 0.006  # metres a top-down grasp keeps the finger tips over what it must not touch below
# Metres each finger may be aimed at, closed to open (the env's gripper controller: -1..+1 maps onto it).
# Aimed past closed, a finger stopped by the object pushes with the drive's stiffness times the overshoot.
FINGER_TARGETS = (-0.04, 0.05)
# A flat object too wide for the fingers (a book lying on a table) is pinched across its thickness once slid out
# over its support's edge (skills/edge_pinch.py): up to this thin, so that the open fingers pass it with room.
FLAT_MAX = 0.06
