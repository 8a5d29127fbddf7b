#!/usr/bin/env bash
# The web selector's end-to-end test drives a real headless Chromium. Install Debian's chromium and
# chromium-driver where they are missing (a no-op otherwise). Where they cannot be installed (no root,
# no package mirror), say so: that one test then skips with its reason.
set -uo pipefail
if command -v chromium >/dev/null 2>&1 && command -v chromedriver >/dev/null 2>&1; then
  exit 0
fi
if [[ "$(id -u)" != 0 ]] || ! command -v apt-get >/dev/null 2>&1; then
  echo "setup-browser: chromium not installed and apt-get unavailable; the browser test will skip" >&2
  exit 0
fi
echo "setup-browser: installing Debian's chromium and chromium-driver" >&2
apt-get update -qq >/dev/null 2>&1 || true
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium chromium-driver >/dev/null 2>&1 \
  || echo "setup-browser: could not install chromium; the browser test will skip" >&2
