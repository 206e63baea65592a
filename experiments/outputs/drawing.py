"""Building and saving many figures at once, half of them in a forked copy of this process.

matplotlib draws on one core; a sweep's plots (11 for the quick sweep, 0.1-0.4 s to build and
0.1-0.5 s to save each) are drawn when nothing else runs. On Linux a forked child, which has the
plans already (the data of each figure and the function that builds it), builds and saves every
other one while this process does the rest. The child only draws and writes PNGs: it touches no Dr.Jit state
and ends with ``os._exit`` (multiprocessing's), so no exit handler of this process runs twice.
Its first error (a full disk) is raised here; an interruption stops both. Elsewhere, or for a few
figures, they are saved one after the other.
"""

from __future__ import annotations

import logging
import multiprocessing
import sys
import warnings
from pathlib import Path

from collections.abc import Callable

from matplotlib.figure import Figure

#: Fewer figures than this are saved here alone (a fork costs more than it saves).
MIN_SHARED = 4
#: How long the child may take (plus per figure) before its share is drawn here: a figure takes ~0.4 s.
CHILD_TIMEOUT_S, CHILD_TIMEOUT_S_PER_FIGURE = 60.0, 10.0

log = logging.getLogger(__name__)


def save_figures(plans: dict[str, Callable[[], Figure]], out: Path, *, dpi: float) -> list[Path]:
    """Each plan's figure, built, as ``out/<stem>.png``; the paths, in the plans' order."""
    jobs = [(plan, out / f"{stem}.png") for stem, plan in plans.items()]
    if len(jobs) < MIN_SHARED or sys.platform != "linux":
        _save(jobs, dpi)
        return [path for _, path in jobs]
    context = multiprocessing.get_context("fork")
    receiver, sender = context.Pipe(duplex=False)
    sys.stdout.flush()  # what is buffered now would be written again by the child
    sys.stderr.flush()
    child = context.Process(target=_save_in_child, args=(jobs[1::2], dpi, sender), daemon=True)
    with warnings.catch_warnings():  # Python >= 3.12 warns of Dr.Jit's idle worker threads
        warnings.simplefilter("ignore", DeprecationWarning)
        child.start()
    sender.close()
    try:
        _save(jobs[0::2], dpi)
        if not receiver.poll(CHILD_TIMEOUT_S + CHILD_TIMEOUT_S_PER_FIGURE * len(jobs)):
            # a child stuck on a lock some thread held at the fork: its share is drawn here instead
            log.warning("plots: the process drawing half of them did not answer; drawing them here")
            child.terminate()
            child.join()
            _save(jobs[1::2], dpi)
            return [path for _, path in jobs]
        error = receiver.recv()
    except EOFError:
        child.join()
        raise RuntimeError(f"plots: the process drawing half of them ended without a word "
                           f"(exit status {child.exitcode})") from None
    except BaseException:
        child.terminate()
        child.join()
        raise
    child.join()
    if error is not None:
        raise error
    return [path for _, path in jobs]


def _save(jobs: list[tuple[Callable[[], Figure], Path]], dpi: float) -> None:
    for plan, path in jobs:
        plan().savefig(path, dpi=dpi)


def _save_in_child(jobs: list[tuple[Callable[[], Figure], Path]], dpi: float, sender) -> None:
    """The child's share; sends None, or the exception that stopped it."""
    try:
        _save(jobs, dpi)
    except BaseException as exc:  # an interruption too: the parent has one of its own
        try:
            sender.send(exc)
        except Exception:  # an exception that does not pickle
            sender.send(RuntimeError(f"{type(exc).__name__}: {exc}"))
    else:
        sender.send(None)
    finally:
        sender.close()
