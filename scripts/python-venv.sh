#!/usr/bin/env bash
# Creates .venv with the Python test clients (ur-rtde, pytest, mcap, websockets) and the
# recording picture's needs (mcap-protobuf-support, matplotlib) unless it already has them.
set -euo pipefail
venv="${1:-.venv}"
if [ -x "$venv/bin/python" ] && "$venv/bin/python" -c "import rtde_receive, pytest, mcap, mcap_protobuf, matplotlib, websockets" 2>/dev/null; then
  exit 0
fi
python3 -m venv "$venv"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r scripts/python-requirements.txt
