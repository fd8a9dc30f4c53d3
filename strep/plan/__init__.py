"""The complete plan: approach, grasp, task motion, release, retreat; timing; output files.

``timing`` times joint motions within the Panda's limits, ``assemble`` builds the
complete plan from the optimizer's joint knots, ``outputs`` writes SPEC section 7.
"""
