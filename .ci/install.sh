#!/usr/bin/env bash
# Install varimo into ./.venv on a fresh machine (Debian 12 as root, or any machine that already
# has python3 with venv), with everything one of two jobs needs:
#
#   bash .ci/install.sh all    varimo with every extra (train, export, preview), editable:
#                              what `varimo demo` needs (README, command 1)
#   bash .ci/install.sh dev    the dev extra, editable, plus what the test suite needs
#                              (README, command 2; .ci/run calls that command)
#
# As root with apt-get it installs the system packages first (only those missing):
#   python3 python3-venv python3-pip   the interpreter and its venv support
#   Mesa (via .ci/install-render-deps.sh, owned by the preview work): headless previews
#   nodejs npm (dev)                   the Khronos glTF validator (npm, into tests/exporters)
#   blender python3-numpy (dev, VARIMO_BLENDER=1, the default; ~650 MB): the Blender import
#                                      tests. Set VARIMO_BLENDER=0 to skip them (they then skip
#                                      with the reason).
# Without root it installs nothing system-wide and says what is missing.
# PYTHON picks the interpreter for the venv (default python3).
set -euo pipefail

cd "$(dirname "$0")/.."
MODE=${1:-dev}
case "$MODE" in
    all|dev) ;;
    *) echo "usage: bash .ci/install.sh [all|dev]" >&2; exit 2 ;;
esac
PY=${PYTHON:-python3}
BLENDER=${VARIMO_BLENDER:-1}
say() { echo "install.sh: $*"; }

have_pkg() { dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q "install ok installed"; }

apt_install() {
    local missing=()
    for p in "$@"; do have_pkg "$p" || missing+=("$p"); done
    if ((${#missing[@]})); then
        say "apt-get install ${missing[*]}"
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
            "${missing[@]}" >/dev/null
    fi
}

if [[ $(id -u) -eq 0 ]] && command -v apt-get >/dev/null; then
    say "apt-get update"
    apt-get update -qq
    apt_install python3 python3-venv python3-pip ca-certificates
    if [[ $MODE == dev ]] && ! command -v npm >/dev/null; then
        apt_install nodejs npm
    fi
    if [[ $MODE == dev && $BLENDER == 1 ]] && ! command -v blender >/dev/null; then
        apt_install blender python3-numpy
    fi
    VARIMO_SKIP_PIP=1 bash .ci/install-render-deps.sh
else
    say "not root (or no apt-get): installing no system packages; previews need Mesa" \
        "(.ci/install-render-deps.sh), the glTF validator needs npm"
fi

if [[ ! -x .venv/bin/python ]]; then
    say "creating .venv with $("$PY" --version 2>&1)"
    "$PY" -m venv .venv
fi
VPY=.venv/bin/python
export PIP_DISABLE_PIP_VERSION_CHECK=1
if [[ $MODE == dev ]]; then
    say "pip install -e .[dev]"
    "$VPY" -m pip install -q -e ".[dev]"
    # the preview tests need imageio-ffmpeg for MP4 (the script pip-installs what is missing)
    PYTHON="$VPY" VARIMO_SKIP_PIP=0 bash .ci/install-render-deps.sh >/dev/null 2>&1 \
        || say "note: render deps check failed; preview tests will say why"
    if command -v npm >/dev/null; then
        say "npm install (glTF validator)"
        npm install --prefix tests/exporters --no-package-lock --no-audit --no-fund \
            --loglevel=error >/dev/null
    else
        say "note: no npm; the glTF validator tests will skip"
    fi
else
    # editable, like dev: commands run from the repository root then cannot pick up the source
    # folder varimo/ in place of the installed package (tests/test_packaging.py proves the
    # non-editable install separately)
    say "pip install -e .[all]"
    "$VPY" -m pip install -q -e ".[all]"
fi

say "versions:"
"$VPY" - <<'EOF'
import importlib, platform, sys
print(f"  python {platform.python_version()} ({sys.executable})")
for mod in ("pip", "numpy", "scipy", "tqdm", "pxr", "pygltflib", "trimesh", "pyrender",
            "imageio", "matplotlib", "pytest", "hypothesis", "ruff", "GPy", "varimo"):
    try:
        m = importlib.import_module(mod)
        v = getattr(m, "__version__", None)
        if mod == "pxr":
            from pxr import Usd
            v = ".".join(map(str, Usd.GetVersion()))
        print(f"  {mod} {v or 'installed'}")
    except Exception as exc:
        print(f"  {mod}: not importable ({type(exc).__name__})")
EOF
echo "  node $(node --version 2>/dev/null || echo absent), npm $(npm --version 2>/dev/null || echo absent)"
echo "  blender $(blender --version 2>/dev/null | head -n 1 | awk '{print $2}' || true)"
say "done ($MODE)"
