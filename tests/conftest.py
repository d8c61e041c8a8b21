import contextlib
import os
import signal

import matplotlib
import pytest
from hypothesis import settings

matplotlib.use("Agg")

# The same examples on every run (a hash of each test seeds Hypothesis), as every seeded test
# here: a property that fails does so on every machine and every run, never once in a while.
# HYPOTHESIS_PROFILE=explore draws new examples each run, to look for failures on purpose.
settings.register_profile("fleetform", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "fleetform"))


@pytest.fixture
def stopped_at_end():
    """``stopped_at_end(proc)``: a process started with ``start_new_session=True`` is killed,
    its whole group with it, and reaped when the test ends, even when it fails."""
    procs = []
    yield procs.append
    for proc in procs:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        for stream in (proc.stdout, proc.stderr):
            if stream:
                stream.close()


def _stderr_until(proc, marker: bytes | tuple[bytes, ...], timeout_s: float = 120.0) -> bytes:
    """What ``proc`` (started with ``stderr=PIPE``) wrote on stderr until ``marker`` (or any of
    a tuple of markers) appeared, it closed stderr, or ``timeout_s`` passed (reads never block
    longer than a second)."""
    import selectors
    import time

    markers = marker if isinstance(marker, tuple) else (marker,)
    seen = b""
    with selectors.DefaultSelector() as sel:
        sel.register(proc.stderr, selectors.EVENT_READ)
        deadline = time.monotonic() + timeout_s
        while not any(m in seen for m in markers) and time.monotonic() < deadline:
            if sel.select(timeout=1.0):
                chunk = os.read(proc.stderr.fileno(), 65536)
                if not chunk:
                    break
                seen += chunk
    return seen


@pytest.fixture
def stderr_until():
    """``stderr_until(proc, marker)``: a running command's stderr up to a line it prints (the
    phase a test interrupts it in), read without blocking past a bounded wait."""
    return _stderr_until
