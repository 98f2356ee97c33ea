"""The robot bridge: executes robot commands on a simulated or a real Stretch.

- backend.py: the RobotBackend interface and the BACKENDS registry (``--backend`` choices)
- sim_backend.py: the simulated Stretch; base_controller.py (diff drive, feedback
  linearisation, drive-then-align), arm_controller.py (lift, arm, gripper),
  world.py (objects, grasp, gravity, affordance effects), faults.py (paper IV-C),
  events.py (``--event`` world changes)
- contact.py: the simulator's contact check at every tick (the URDF Stretch of services.kernel
  against every body), which stops the robot on a collision
- stretch_backend.py: the real Stretch through stretch_body; stretch_preflight.py (homed, runstop,
  battery, ranges: ``tamp bridge --backend stretch --check``), stretch_grip.py (did the fingers
  close on the object)
- the speed profile the simulator, stretch_body's commands and every timeout share is the kernel's
  (services/kernel/speed_profile.py): the planner estimates durations with it too
- safety.py: the checks every command passes before anything moves
- service.py / command.py: ``tamp bridge``; pacing.py: simulated vs wall time
"""
