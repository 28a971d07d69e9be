"""Where the tests find the repository and the shared third-party logs (``../shared/data``
beside the repository; tests that need it carry the ``data`` marker and skip without it)."""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
