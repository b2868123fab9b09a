"""The process: usable cores, devices, the progress bar and seeding."""
