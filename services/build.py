"""Build the native artefacts cathlab ships as sources (run by ``make build``).

Each builder is idempotent and skips work whose inputs have not changed.
"""
from __future__ import annotations

import importlib
import sys

#: modules exposing ``build() -> None``; a module that does not exist yet is skipped.
BUILDERS = (
    "services.fmu_build",
    "haptic_gateway.build_client",
    "services.kernel_build",
)


def main() -> int:
    for name in BUILDERS:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name and name.startswith(exc.name):
                continue
            raise
        module.build()
    return 0


if __name__ == "__main__":
    sys.exit(main())
