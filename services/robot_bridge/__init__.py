"""The robot bridge: executes robot commands on a simulated or a real Stretch.

- backend.py: the RobotBackend interface and the BACKENDS registry (``--backend`` choices)
- sim_backend.py: the simulated Stretch; base_controller.py (diff drive, feedback
  linearisation, drive-then-align), arm_controller.py (lift, arm, gripper),
  world.py (objects, grasp, gravity, affordance effects), faults.py (paper IV-C),
  events.py (``--event`` world changes), geometry.py (frames)
- stretch_backend.py: the real Stretch through stretch_body
- safety.py: the checks every command passes before anything moves
- service.py / command.py: ``tamp bridge``; pacing.py: simulated vs wall time
- stretch_model.py: the Stretch numbers (from services.motion.stretch) plus the bridge's own
"""
