"""Data path: every source becomes a track table, then instances, then batches."""
