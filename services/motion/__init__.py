"""The motion planner (paper sections III-C to III-E): does a plan step work geometrically, and how.

Read in this order:

- ``stretch``: the Stretch's numbers (URDF-derived) and ``gripper_position``.
- ``geometry``: object poses, solid parts (box, open container, mesh), manipulation points.
- ``collision``: FCL obstacles and swept-volume queries.
- ``free_space`` / ``roadmap`` / ``sampling``: FINDFREESPACE, VISIBILITYROADMAP, SAMPLEPOSE.
- ``arm``: GENERATEARMWP (lift/extension waypoints, retraction).
- ``drive``: turning and driving with the arm tucked.
- ``world_model``: one world snapshot's derived data, cached by a hash of it.
- ``primitives``: the step forms and ``plan_motion(request) -> reply`` (the entry point).
- ``simulate``: the world after a step (``apply_motion``), for chaining steps.
- ``plot``: ``plot_plan``; ``command``: the ``tamp motion`` service.
"""
