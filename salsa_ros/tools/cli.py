# Copyright 2026 salsa_ros developers
# SPDX-License-Identifier: Apache-2.0
"""One-line command-line errors shared by the salsa-* tools.

A user's mistake (an unknown environment id, a file that is not a policy, a missing
flag) ends a tool with ``<prog>: error: <one line>`` on stderr and exit status 2, as
argparse does for its own errors, and never with a traceback.
"""
from __future__ import annotations

import sys
from typing import NoReturn


def fail(prog: str, message: str) -> NoReturn:
    """Print ``prog: error: message`` (first line only) to stderr and exit with status 2."""
    line = str(message).strip().splitlines()[0] if str(message).strip() else "failed"
    print(f"{prog}: error: {line}", file=sys.stderr)
    raise SystemExit(2)


def checked_env_id(prog: str, env_id: str) -> str:
    """Return ``env_id`` after checking that it names an environment (``resolve_env_id``), else ``fail``.

    The id is returned as given (``module:Id`` kept), so model files record the form that
    re-imports the user's module.
    """
    from salsa_ros.tools.envs import EnvIdError, resolve_env_id
    try:
        resolve_env_id(env_id)
    except EnvIdError as e:
        fail(prog, str(e))
    return env_id
