#!/usr/bin/env bash
# Set up fakefur_mi on a fresh Debian/Ubuntu machine: the system LLVM that
# Dr.Jit's LLVM backend needs, Chromium (the viewer's browser tests drive it),
# a virtual environment in .venv, the package with its extras. Idempotent; run
# from anywhere.
set -euo pipefail
cd "$(dirname "$0")/.."

# Dr.Jit 1.5 aborts with LLVM 14/15 ("Cannot select ... fminimum"); libllvm19 works.
PY=${PYTHON:-python3}
PKGS=""
ls /usr/lib/*/libLLVM-19.so* /usr/lib/*/libLLVM.so.19* >/dev/null 2>&1 || PKGS="libllvm19"
"$PY" -c "import ensurepip, venv" 2>/dev/null || PKGS="$PKGS python3-venv"
# fakefur view's tests run headless Chromium from the distribution (Playwright's
# own browser download is not used)
command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 \
    || PKGS="$PKGS chromium"
if [ -n "$PKGS" ]; then
    SUDO=""
    [ "$(id -u)" -eq 0 ] || SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq $PKGS >/dev/null
fi

[ -x .venv/bin/python ] || "$PY" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
# the exact versions tested (constraints.txt) within pyproject.toml's ranges
.venv/bin/python -m pip install -q -c constraints.txt -e '.[test,bench,fit,view]'
echo "fakefur_mi is set up in .venv"
