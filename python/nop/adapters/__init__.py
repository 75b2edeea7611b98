"""nop to other frameworks: `nop.adapters.gym` (Gymnasium environments, registering
``nop/DelayedArm-v0``), `nop.adapters.ros` (the ROS 2 adapter) and `nop.adapters.mujoco_plant`
(MuJoCo as the plant of nop's loop).

Importing this package imports nothing (each adapter imports its framework when used).
"""
