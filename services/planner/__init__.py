"""The symbolic planner, the feasibility loop and the executive (paper section III-B).

Read in pipeline order:

- ``symbolic_state``: what PDDL sees of the world (SymbolicState), initial_state, goal_holds,
  state_from_world (WorldState facts -> SymbolicState).
- ``pddl``: domain_pddl(scene), problem_pddl(scene, state, extra_disable, prune).
- ``solver``: Fast Downward kept warm (translator in-process, search binary per call).
- ``symbolic_planner``: Planner (holds the warm solver), plan_from_state, reasons for infeasibility.
- ``state_search``: uniform-cost search over the translated task's states (the state-aware loop).
- ``sim_state``: SimState, the world carried forward step by step during the motion check.
- ``feasibility``: plan_feasible (paper / state_aware modes), failing_pair, motion_check.
- ``executive``: plan from the observed world, execute, watch, replan; ``mailbox`` its inputs,
  ``world_view`` how it sees the world, ``step_commands`` the robot command of each step and its
  expected effect, ``plan_message`` the PlanMsg it publishes.
- ``command``: `tamp plan`; ``service``: `tamp planner`.
"""
