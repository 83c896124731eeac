"""Golden test: every pinned env configuration replays exactly the recorded episodes.

Each case's fingerprint (sha256 of the full state trajectory, observations, rewards, costs, dones and infos,
floats hashed through their exact bytes) must equal the one stored in ``fingerprints.json``. These are
same-machine, same-code comparisons of our own deterministic simulators, so equality is exact, not within a
tolerance; a refactor that keeps behaviour bit-identical keeps every digest. Regenerate the file with
``python tools/make_golden.py`` only for an intended behaviour change.
"""

from __future__ import annotations

import json

import pytest
from golden_cases import GOLDEN_FILE, cases, readable_path_cases

_STORED = json.loads(GOLDEN_FILE.read_text())
_CASES = dict(cases())
_READABLE = dict(readable_path_cases())


def test_every_case_is_stored():
    assert sorted(_CASES) == sorted(_STORED)


@pytest.mark.parametrize("case_id", sorted(_CASES))
def test_fingerprint(case_id):
    current = _CASES[case_id]()
    stored = _STORED[case_id]
    changed = sorted(part for part in stored if current.get(part) != stored[part])
    assert not changed, f"{case_id}: {', '.join(changed)} changed"


@pytest.mark.parametrize("case_id", sorted(_READABLE))
def test_readable_path_matches_fused(case_id):
    """Parity: the call-by-call step (no fused kernels) replays the stored episodes bit for bit."""
    current = _READABLE[case_id]()
    stored = _STORED[case_id]
    changed = sorted(part for part in stored if current.get(part) != stored[part])
    assert not changed, f"{case_id}: {', '.join(changed)} differ on the readable path"
