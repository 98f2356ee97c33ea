"""The MCAP recorder and the one reader of episode logs.

- :mod:`.episode_writer` - the core: samples in, validated messages with schemas out, gaps and drops counted.
- :mod:`.recorder` - the `tamp record` service: Zenoh callback enqueues, a writer thread writes and
  closes a chunk every 0.5 s (a SIGKILL loses at most about a second).
- :mod:`.logfile` - :func:`read_messages` / :class:`LogReader`: every readable message of a log,
  complete or cut short, with one clear error for a missing file, a non-MCAP file or another schema version.
- :mod:`.recover` - `tamp record --recover`: a valid copy of a log whose recorder was killed.
"""
