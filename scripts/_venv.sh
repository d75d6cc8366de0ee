# Sourced by scripts/demo and scripts/test: pick the Python to use.
# Inside an active virtual environment use it; otherwise create (once) and use ./.venv.
if [ -n "${VIRTUAL_ENV:-}" ]; then
  PY="${VIRTUAL_ENV}/bin/python"
else
  if [ ! -x .venv/bin/python ]; then
    PYTHON="${PYTHON:-python3}"
    "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))' || {
      echo "photoelastic needs Python >= 3.11 (found: $("$PYTHON" --version 2>&1))" >&2; exit 2; }
    "$PYTHON" -m venv .venv
  fi
  PY="$(pwd)/.venv/bin/python"
fi
