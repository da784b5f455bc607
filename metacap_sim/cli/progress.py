"""Progress on stderr for command-line work that takes seconds (large tables, compilation).

A bar that ticks with the elapsed time while the work runs, on stderr only and only when
stderr is a terminal (tqdm's own rule), so ``--json`` output and piped logs stay clean.
"""

import shutil
import sys
import threading
from contextlib import contextmanager


@contextmanager
def working(description, expected_s):
    """Show ``description`` with a bar filling over ``expected_s`` seconds until the block ends."""
    from tqdm import tqdm

    width = shutil.get_terminal_size().columns or 80  # 0 on pseudo-terminals without a size
    bar = tqdm(total=round(expected_s, 1), desc=description, file=sys.stderr, disable=None,
               leave=False, unit="s", ncols=min(width, 100), bar_format="{desc}: {bar} {elapsed}")
    done = threading.Event()

    def tick():
        while not done.wait(0.1):
            bar.update(min(0.1, bar.total - bar.n))

    thread = threading.Thread(target=tick, daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()
        bar.close()
