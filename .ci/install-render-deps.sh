#!/usr/bin/env bash
# Install what varimo's headless previews (varimo.exporters.preview) need on a fresh Debian 12,
# as root. Idempotent and quiet: it installs only what is missing and prints one line.
#
# Debian packages (Mesa's software renderer, llvmpipe; no GPU and no display needed):
#   libegl1 libegl-mesa0  EGL through glvnd + Mesa's EGL vendor  (PYOPENGL_PLATFORM=egl, default)
#   libgl1                desktop GL entry points (libGL.so.1) that PyOpenGL loads
#   libgl1-mesa-dri       the swrast/llvmpipe DRI driver behind Mesa's EGL
#                         (libegl-mesa0 does not depend on it, so it must be named)
#   libosmesa6            the OSMesa fallback (PYOPENGL_PLATFORM=osmesa; needs PyOpenGL >= 3.1.4)
#
# Python packages: when PYTHON (default: the first of /work/venv/bin/python and python3 that
# exists) lacks them, pip installs pyrender, trimesh, imageio, imageio-ffmpeg (MP4) and matplotlib.
# Set VARIMO_SKIP_PIP=1 to install only the Debian packages.
set -euo pipefail

PKGS=(libegl1 libegl-mesa0 libgl1 libgl1-mesa-dri libosmesa6)

missing=()
for p in "${PKGS[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
        missing+=("$p")
    fi
done
if ((${#missing[@]})); then
    if [[ $(id -u) -ne 0 ]]; then
        echo "install-render-deps: need root to install: ${missing[*]}" >&2
        exit 1
    fi
    export DEBIAN_FRONTEND=noninteractive
    log=$(mktemp)
    if ! { apt-get update -qq && apt-get install -y -qq --no-install-recommends "${missing[@]}"; } \
        >"$log" 2>&1; then
        cat "$log" >&2
        echo "install-render-deps: apt-get failed for: ${missing[*]}" >&2
        exit 1
    fi
    rm -f "$log"
fi

pip_done="no python packages needed"
if [[ "${VARIMO_SKIP_PIP:-0}" != 1 ]]; then
    PY=${PYTHON:-}
    if [[ -z "$PY" ]]; then
        if [[ -x /work/venv/bin/python ]]; then PY=/work/venv/bin/python; else PY=python3; fi
    fi
    if ! "$PY" -c "import pyrender, trimesh, imageio, imageio_ffmpeg, matplotlib" 2>/dev/null; then
        "$PY" -m pip install -q --disable-pip-version-check \
            "pyrender>=0.1.45" "trimesh>=3.20" "imageio>=2.20" imageio-ffmpeg "matplotlib>=3.5"
        pip_done="python packages installed into $("$PY" -c 'import sys; print(sys.prefix)')"
    fi
fi
echo "install-render-deps: ok (debian: ${missing[*]:-nothing missing}; $pip_done)"
