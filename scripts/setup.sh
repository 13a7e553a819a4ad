#!/usr/bin/env bash
# Set up everything on a fresh Debian machine with Python 3.11: system packages, the virtual
# environment .venv with the `sketch2motion` command, and the Node tools (glTF validator,
# three.js, Playwright). Idempotent: a second run only checks.
set -euo pipefail
cd "$(dirname "$0")/.."

need_apt=()
command -v node >/dev/null 2>&1 || need_apt+=(nodejs npm)
python3 -c "import venv, ensurepip" >/dev/null 2>&1 || need_apt+=(python3-venv)
# The preview's OpenGL renderer: libEGL and Mesa (llvmpipe on a CPU-only machine). Without them
# the preview falls back to the torch rasterizer.
ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1' || need_apt+=(libegl1)
ldconfig -p 2>/dev/null | grep -q 'libEGL_mesa.so.0' || need_apt+=(libegl-mesa0)
ls /usr/lib/*/dri/swrast_dri.so >/dev/null 2>&1 || need_apt+=(libgl1-mesa-dri)
if [ ${#need_apt[@]} -gt 0 ]; then
  echo "setup: installing ${need_apt[*]} with apt-get"
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need_apt[@]}" >/dev/null
fi

PY=${PYTHON:-python3.11}
command -v "$PY" >/dev/null 2>&1 || PY=python3
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv"
  "$PY" -m venv .venv
fi
stamp=.venv/.installed-$(sha256sum pyproject.toml | cut -c1-16)
if [ ! -f "$stamp" ]; then
  echo "setup: installing the project into .venv (CPU torch 2.13.0)"
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e '.[dev,diffusion]'
  rm -f .venv/.installed-*; touch "$stamp"
fi

lock=node_modules/.installed-$(sha256sum package-lock.json | cut -c1-16)
if [ ! -f "$lock" ]; then
  echo "setup: installing Node tools (npm ci)"
  npm ci --no-audit --no-fund --loglevel=error
  touch "$lock"
fi
if [ -x scripts/vendor_web.sh ]; then bash scripts/vendor_web.sh; fi
echo "setup: ready (.venv/bin/sketch2motion)"
