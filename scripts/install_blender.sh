#!/usr/bin/env bash
# Debian's blender 3.4 (headless GLB import tests) and, in .blender-numpy, a numpy older than 1.24
# for its glTF importer (Blender runs the system Python 3.11; the project's .venv is untouched).
set -euo pipefail
cd "$(dirname "$0")/.."
if ! command -v blender >/dev/null 2>&1; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq blender >/dev/null) \
    || { echo "install_blender: blender could not be installed; its tests will be skipped" >&2; exit 0; }
fi
target="${S2M_BLENDER_NUMPY:-.blender-numpy}"
if [ ! -d "$target/numpy" ]; then
  # The .venv's pip (Python 3.11, as Blender's) fetches the wheel; --target keeps it out of the venv.
  .venv/bin/python -m pip install -q --no-deps --target "$target" 'numpy<1.24' 2>/dev/null \
    || echo "install_blender: numpy<1.24 could not be installed; the Blender tests will be skipped" >&2
fi
