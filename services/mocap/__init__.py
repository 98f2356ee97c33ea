"""Motion capture and the world state (paper, sections III-B-4 and IV-A).

Pipeline, in module order:

* sources yield :class:`~services.mocap.frames.Frame` objects: ``sim_source``
  (ground truth upsampled to 240 Hz), ``natnet_source`` (OptiTrack Motive via the
  ``natnet`` client), ``log_source`` (an MCAP log);
* ``frame_filter`` drops and counts bad bodies and stamps;
* ``world_state`` (with ``facts``, on top of ``services.kernel.contents``) turns frames,
  contents and the robot state into WorldState and WorldEvent messages, only on change;
* ``pipeline`` and ``service`` are the thin shell on the bus; ``command`` the CLI;
* ``natnet_protocol`` and ``natnet_emulator`` stand in for Motive in tests and demos.
"""
