#!/usr/bin/env bash
# Set up everything and run the whole test suite (slow, service and browser tests included).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
if [ -f scripts/services.sh ]; then bash scripts/services.sh; fi
if [ -f scripts/install_browser.sh ]; then bash scripts/install_browser.sh; fi
# Blender imports every kind of GLB the project writes (tests/pipeline/io/test_blender.py).
if [ -f scripts/install_blender.sh ]; then bash scripts/install_blender.sh; fi
# The deployment test checks docker-compose.yml with Debian's docker-compose (no engine needed).
if ! command -v docker-compose >/dev/null 2>&1 && ! docker compose version >/dev/null 2>&1; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq docker-compose >/dev/null) \
    || echo "test: docker-compose could not be installed; the compose check will be skipped" >&2
fi
export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1 OMP_WAIT_POLICY=PASSIVE
set +e
.venv/bin/python -m pytest -q -p no:cacheprovider "$@"
rc=$?
set -e
if [ "$rc" -eq 5 ]; then echo "test: pytest collected no tests" >&2; exit 1; fi
exit "$rc"
