#!/usr/bin/env bash
# Make sure SAPIEN finds a Vulkan device. Where none exists (CPU-only machines), set up Mesa's software
# rasteriser (lavapipe) from Debian bookworm-backports under .vendor/vulkan/, without touching /etc/apt.
#
# Why backports: Debian 12's own lavapipe (Mesa 22.3) lacks descriptorBindingPartiallyBound, which SAPIEN
# needs ("failed to find a rendering device"); the backports Mesa (25.x) has it. Debian 12's libvulkan1 and
# mesa-vulkan-drivers are still installed system-wide for the runtime libraries the newer driver links to.
#
# The result is .vendor/vulkan/lvp_icd.json; worlds.vulkan.ensure_vulkan_env() points VK_ICD_FILENAMES at it
# when that variable is unset. Idempotent: a second run checks the device and exits.
#
# Environment: FETCHCARRY_PYTHON (interpreter with sapien; default .venv/bin/python, then python3).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENDOR="$ROOT/.vendor"
VK_DIR="$VENDOR/vulkan"
ICD="$VK_DIR/lvp_icd.json"
APT_DIR="$VENDOR/apt"
PY="${FETCHCARRY_PYTHON:-}"
if [[ -z "$PY" ]]; then
  if [[ -x "$ROOT/.venv/bin/python" ]]; then PY="$ROOT/.venv/bin/python"; else PY="$(command -v python3 || true)"; fi
fi

log() { echo "setup-vulkan: $*" >&2; }

# Exit status 0 when a render device can be created with the environment given on the command line.
# Runs in a subprocess so a crashing driver cannot take this script down with it.
device_works() {
  if [[ -n "$PY" ]] && "$PY" -c "import sapien" >/dev/null 2>&1; then
    env "$@" timeout 120 "$PY" -c "import sapien; sapien.render.RenderSystem()" >/dev/null 2>&1
    return $?
  fi
  if command -v vulkaninfo >/dev/null 2>&1; then
    env "$@" timeout 60 vulkaninfo --summary >/dev/null 2>&1
    return $?
  fi
  return 1
}

if device_works; then
  log "a Vulkan device already works with the current environment; nothing to do"
  exit 0
fi
if [[ -f "$ICD" ]] && device_works VK_ICD_FILENAMES="$ICD"; then
  log "vendored lavapipe works ($ICD); nothing to do"
  exit 0
fi

log "no working Vulkan device; installing software Vulkan (lavapipe)"

SUDO=""
if [[ "$(id -u)" != 0 ]]; then SUDO="sudo"; fi

# 1. Debian 12 runtime libraries (the loader and the libraries the backports driver links against).
if ! dpkg -s libvulkan1 mesa-vulkan-drivers >/dev/null 2>&1; then
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq libvulkan1 mesa-vulkan-drivers >/dev/null
fi

# 2. The mirror the system already uses (first URI of the main Debian archive in deb822 sources).
SOURCES=/etc/apt/sources.list.d/debian.sources
MIRROR="$(awk '/^URIs:/ {for (i = 2; i <= NF; i++) if ($i !~ /security/) {print $i; exit}}' "$SOURCES")"
if [[ -z "$MIRROR" ]]; then
  log "error: no Debian mirror found in $SOURCES"
  exit 1
fi

# 3. Private apt state: only bookworm-backports, lists and cache under .vendor/apt.
mkdir -p "$APT_DIR/lists/partial" "$APT_DIR/cache/archives/partial" "$APT_DIR/etc" "$APT_DIR/debs"
cat > "$APT_DIR/etc/backports.list" <<LIST
deb [signed-by=/usr/share/keyrings/debian-archive-keyring.gpg] $MIRROR bookworm-backports main
LIST
APT_OPTS=(
  -o "Dir::Etc::SourceList=$APT_DIR/etc/backports.list"
  -o "Dir::Etc::SourceParts=-"
  -o "Dir::State::Lists=$APT_DIR/lists"
  -o "Dir::Cache=$APT_DIR/cache"
  -o "APT::Get::List-Cleanup=0"
)
# As root, apt drops to user _apt for downloads, which cannot write into the project folder.
if [[ "$(id -u)" == 0 ]]; then APT_OPTS+=(-o "APT::Sandbox::User=root"); fi
apt-get "${APT_OPTS[@]}" update -qq
VERSION="$(apt-cache "${APT_OPTS[@]}" madison mesa-vulkan-drivers | awk -F'|' '/bookworm-backports/ {gsub(/ /, "", $2); print $2; exit}')"
if [[ -z "$VERSION" ]]; then
  log "error: mesa-vulkan-drivers not found in bookworm-backports at $MIRROR"
  exit 1
fi
log "fetching mesa-vulkan-drivers $VERSION from bookworm-backports"
(cd "$APT_DIR/debs" && apt-get "${APT_OPTS[@]}" download -qq "mesa-vulkan-drivers=$VERSION")

# 4. Unpack into a temporary folder and swap it in, so an interrupted run never leaves a half tree.
DEB="$(ls -t "$APT_DIR"/debs/mesa-vulkan-drivers_*.deb | head -n1)"
TMP="$(mktemp -d "$VK_DIR.tmp.XXXXXX")"
dpkg -x "$DEB" "$TMP/mesa"
LIB="$(find "$TMP/mesa" -name libvulkan_lvp.so | head -n1)"
if [[ -z "$LIB" ]]; then
  log "error: libvulkan_lvp.so not in $DEB"
  rm -rf "$TMP"
  exit 1
fi
LIB_FINAL="$VK_DIR/${LIB#"$TMP/"}"
cat > "$TMP/lvp_icd.json" <<JSON
{
  "file_format_version": "1.0.0",
  "ICD": {"library_path": "$LIB_FINAL", "api_version": "1.3.0"}
}
JSON
rm -rf "$VK_DIR.old"
if [[ -d "$VK_DIR" ]]; then mv "$VK_DIR" "$VK_DIR.old"; fi
mv "$TMP" "$VK_DIR"
rm -rf "$VK_DIR.old"

if device_works VK_ICD_FILENAMES="$ICD"; then
  log "ok: software Vulkan ready ($ICD)"
else
  log "error: lavapipe installed at $ICD but SAPIEN still finds no rendering device"
  exit 1
fi
