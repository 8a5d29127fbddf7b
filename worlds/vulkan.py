"""Point the Vulkan loader at the project's software renderer before SAPIEN starts.

On CPU-only machines `scripts/setup-vulkan.sh` (make vulkan) unpacks Mesa's lavapipe under
`.vendor/vulkan/` and writes `lvp_icd.json`; nothing in the system is configured to find it, so every process
that renders (tests, CLI, Ray workers) calls `ensure_vulkan_env()` before SAPIEN creates a render device.
Ray workers inherit the driver's environment, so the driver must call it before Ray starts.

Precedence: an explicit VK_ICD_FILENAMES is left alone (the user or a real GPU driver knows best); otherwise
FETCHCARRY_VULKAN_ICD names the ICD file; otherwise the project's `.vendor/vulkan/lvp_icd.json` is used if it
exists. Nothing is set where none of these applies (a machine with a system Vulkan driver).
"""

from __future__ import annotations

import os
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parent.parent
VENDORED_ICD = PROJECT_ROOT / ".vendor" / "vulkan" / "lvp_icd.json"


def ensure_vulkan_env(environ: dict[str, str] | None = None) -> str | None:
    """Set VK_ICD_FILENAMES (in `environ`, default `os.environ`) if unset; return the value in effect."""
    env = os.environ if environ is None else environ
    if env.get("VK_ICD_FILENAMES"):
        return env["VK_ICD_FILENAMES"]
    chosen = env.get("FETCHCARRY_VULKAN_ICD") or (str(VENDORED_ICD) if VENDORED_ICD.is_file() else None)
    if chosen:
        env["VK_ICD_FILENAMES"] = chosen
    return chosen
