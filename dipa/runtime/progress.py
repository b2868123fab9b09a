"""The progress bar every long job shows."""

from __future__ import annotations

from tqdm import tqdm


class ProgressBar(tqdm):
    """A tqdm bar without tqdm's monitor thread, which redraws a bar whose updates have
    stalled and which even a disabled bar starts: a second thread makes forking unsafe,
    and the co-simulation forks its pools' workers and its prediction worker."""

    monitor_interval = 0
