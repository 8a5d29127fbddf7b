"""Fetch's parallel gripper, as numbers other packages may read without importing the simulator.

Why a module of its own: episode selection (the orchestrator) skips instructions whose target no gripper
opening could span, and it must not pull in SAPIEN to learn one number.
"""

MAX_OPENING = 0.097  # metres: widest object the fingers close around
FULLY_OPEN = 0.1  # metres between the fingers when open
