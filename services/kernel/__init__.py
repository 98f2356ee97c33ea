"""The lower layer every service shares and that imports none of them.

- ``scene`` / ``scene_loader`` / ``scene_schema``: the scene file's model, its validation
  (one-line errors with the field path), its JSON Schema; ``goal``: goal literals.
- ``contents``: what objects have at the start (the file's ``has`` plus geometry: demo 2's ladle).
- ``pose``: poses and frames on scipy.spatial.transform.
- ``stretch``: the Stretch's numbers (joint ranges, speeds, the planner's box model);
  ``stretch_urdf``: the Stretch from its own URDF meshes; ``solids``, ``robot_contacts``,
  ``allowed_contacts``: contact between the URDF Stretch and the world (the simulator's judge).
- ``step``: a plan step, parsed once; ``ids``: the ids of requests and commands.
- ``messages``: every message type and the key it travels on; ``errors``: the one exception root.

Nothing here knows about Zenoh, processes or a particular service: services import the
kernel, never the other way round (tests/test_layers.py checks it).
"""
