"""The motion planner (paper sections III-C to III-E): does a plan step work geometrically, and how.

Read in this order:

- ``motion_planner``: ``plan_motion(request) -> reply``, the one entry point (pure: depends only on
  the request and its seed).
- ``primitives``: the motion primitive of each step form (gofromto, move, grip, ungrip, do/cease).
- ``navigation``: Algorithm 1, ``navigate_and_reach`` (the navigation controller).
- ``free_space`` / ``sampling`` / ``roadmap``: FINDFREESPACE, SAMPLEPOSE, VISIBILITYROADMAP.
- ``arm``: GENERATEARMWP (lift/extension waypoints, retraction); ``drive``: turning and driving with
  the arm tucked.
- ``snapshot``: one request's world and the robot in it, with the lookups the primitives need.
- ``geometry``: object solids (box, open container, mesh) and manipulation points; ``collision``: FCL
  obstacles and swept-volume queries; ``world_model``: one snapshot's derived data, cached.
- ``plot``: ``plot_plan``; ``service``: the ``tamp motion`` process.

The Stretch's numbers are the kernel's (``services.kernel.stretch``).
"""
