"""What native decoders say on the process's stderr, caught per decode.

libjpeg reports corrupt scan data ("Corrupt JPEG data: premature end of data segment")
only as a line on file descriptor 2 and decodes on, so a damaged frame would pass as
good: the decoders run with fd 2 pointed at a temporary file and the lines become the
frame's ``decoder_warnings``. A lock serialises the swap (fd 2 is process-wide); it
costs ~0.05 ms per decode.
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager

_STDERR_LOCK = threading.Lock()


@contextmanager
def native_messages() -> Iterator[list[str]]:
    """Lines native decoders (libjpeg, libpng, libtiff) write to file descriptor 2 meanwhile:
    libjpeg reports corrupt scan data ("Corrupt JPEG data: ...") only there and decodes on."""
    lines: list[str] = []
    with _STDERR_LOCK, tempfile.TemporaryFile() as tmp:
        try:
            sys.stderr.flush()
            saved = os.dup(2)
        except (OSError, ValueError):     # no fd 2 to borrow (an embedded interpreter)
            yield lines
            return
        os.dup2(tmp.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            text = tmp.read(1 << 16).decode("utf-8", "replace")
            lines.extend(" ".join(t.split())[:200] for t in text.splitlines() if t.strip())
