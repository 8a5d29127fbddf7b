"""Simulated homes for fetch-and-carry: WorldSpec data, a seeded generator, one ManiSkill env for all worlds,
Fetch pre-exploration, instructions with ground truth, and the dataset builder. See worlds/README.md.

Importing this package imports no simulator; `worlds.env` does (and calls `worlds.vulkan.ensure_vulkan_env`
first).
"""
