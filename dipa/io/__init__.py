"""Files: atomic writes and the output lock, the predictions file, and provenance."""
