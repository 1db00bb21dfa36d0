#!/usr/bin/env bash
# Installs what vobench needs on a fresh Debian machine, idempotently (fast when done):
#  - Debian: Mesa's software Vulkan (lavapipe) + the Vulkan loader, so wgpu finds an adapter
#    without a GPU; ffmpeg for `vobench vo VIDEO`; fontconfig + DejaVu for text in plots.
#  - a Python venv in ./.venv with the pinned packages of ci/requirements.txt.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"

apt_pkgs=(mesa-vulkan-drivers libvulkan1 ffmpeg libfontconfig1-dev fonts-dejavu-core)
missing=()
for p in "${apt_pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing Debian packages: ${missing[*]}"
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

venv="$root/.venv"
stamp="$venv/.requirements.sha256"
want=$(sha256sum ci/requirements.txt | cut -d' ' -f1)
if [ ! -x "$venv/bin/python" ] || [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "setup: creating Python venv in .venv (pinned: ci/requirements.txt)"
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q --disable-pip-version-check --upgrade pip
  "$venv/bin/pip" install -q --disable-pip-version-check -r ci/requirements.txt
  echo "$want" > "$stamp"
fi
echo "setup: ok (venv: .venv, Vulkan: $(ls /usr/share/vulkan/icd.d/ 2>/dev/null | tr '\n' ' '))"
