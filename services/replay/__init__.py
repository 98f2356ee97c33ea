"""Putting a log back to use: playback, deterministic verification and the Rerun view.

- :mod:`.playback` - which messages and when (rate, start, topic globs, loop); pure.
- :mod:`.replayer` - `tamp replay`: publishes with the original headers; `--verify` front end.
- :mod:`.verify` - the VERIFIERS registry (topic key -> recompute) and the exact comparison with a diff.
- :mod:`.view_geometry` / :mod:`.view` - `tamp view`: the episode as a Rerun recording.
- :mod:`.audit` - `tamp audit`: contact recomputed from a log with the URDF Stretch.
"""
