#!/usr/bin/env bash
# Part of `make setup` (never of `make test`): the web selector's end-to-end test drives a real headless
# Chromium. Install Debian's chromium and chromium-driver where they are missing (a no-op otherwise),
# saying which packages apt-get installs. Where they cannot be installed (not root, no apt-get, no package
# mirror), say so: that one test then skips with its reason.
set -uo pipefail
PACKAGES=(chromium chromium-driver)
if command -v chromium >/dev/null 2>&1 && command -v chromedriver >/dev/null 2>&1; then
  exit 0
fi
if [[ "$(id -u)" != 0 ]] || ! command -v apt-get >/dev/null 2>&1; then
  echo "setup-browser: chromium not installed and apt-get unavailable (needs root); the browser test will skip" >&2
  exit 0
fi
echo "setup-browser: installing Debian's ${PACKAGES[*]} with apt-get (for the web selector's browser test)" >&2
apt-get update -qq >/dev/null 2>&1 || true
# A dry run first lists every package that will be installed, dependencies included.
plan=$(apt-get install -s -y "${PACKAGES[@]}" 2>/dev/null | awk '/^Inst /{v = $3; gsub(/[()]/, "", v); print "  " $2, v}')
if [[ -z "$plan" ]]; then
  echo "setup-browser: apt-get cannot install ${PACKAGES[*]} (no package list or mirror); the browser test will skip" >&2
  exit 0
fi
echo "setup-browser: apt-get will install $(wc -l <<<"$plan") packages:" >&2
echo "$plan" >&2
if DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${PACKAGES[@]}" >/dev/null 2>&1; then
  echo "setup-browser: installed $(dpkg-query -W -f='${Package} ${Version}  ' "${PACKAGES[@]}" 2>/dev/null)" >&2
else
  echo "setup-browser: could not install ${PACKAGES[*]}; the browser test will skip" >&2
fi
