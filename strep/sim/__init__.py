"""Physics in the loop: a plan executed by a simulated Franka Panda in MuJoCo.

- :mod:`strep.sim.panda` — the Panda from the optimizer's example-robot-data URDF, with
  the controller's gains and the data sheet's torque and grip-force limits;
- :mod:`strep.sim.scene` — the deployment scene from a world case's truth (free bodies,
  articulated fixtures, static supports, the table);
- :mod:`strep.sim.control` — pure numpy: the plan's 100 Hz knots interpolated to the
  simulation step and the joint control law;
- :mod:`strep.sim.execute` — streaming a ``trajectory.npz`` and recording what happened;
- :mod:`strep.sim.judge` — the bench's success checks on the simulated state, with the
  physical reasons where physics and kinematics disagree;
- :mod:`strep.sim.outputs` — the recorded trajectories, ``sim.json`` and plots.

MuJoCo is imported inside functions only. Frames: world = Panda base ``panda_link0``,
metres, radians, seconds, newtons.
"""
