"""Suite-wide setup: keep Ray's side effects (``~/ray_results``, ``~/.ray``, logs) inside a temp dir.

``HOME`` and ``RAY_TMPDIR`` must be set before Ray is imported anywhere, so this runs at collection time.
Per-area fixtures (ASCII sites, crowd states, the shared ``ray_session``) live in the sub-folders'
``conftest.py`` files.
"""

from __future__ import annotations

import os
import tempfile

_SANDBOX = tempfile.mkdtemp(prefix="crowdgrid-tests-")
os.environ["HOME"] = _SANDBOX
os.environ.setdefault("RAY_TMPDIR", os.path.join(_SANDBOX, "ray"))
os.environ.setdefault("RAY_AUTH_MODE", "disabled")
os.environ.setdefault("TUNE_RESULT_DIR", os.path.join(_SANDBOX, "ray_results"))
os.makedirs(os.environ["RAY_TMPDIR"], exist_ok=True)
