"""WindSAR simulator: PyBullet districts with a drone in wind, perception, observation, reward, envs.

Entry points: :class:`sim_server.vec_env.DistrictVecEnv` (rsl-rl), gymnasium id ``WindSAR-District-v0``
(:class:`sim_server.gym_env.DistrictEnv`), ``python -m sim_server.render_episode``.
"""

import gymnasium as _gym

if "WindSAR-District-v0" not in _gym.registry:
    _gym.register(id="WindSAR-District-v0", entry_point="sim_server.gym_env:DistrictEnv")
