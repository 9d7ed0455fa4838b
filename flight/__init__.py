"""How a pilot flies: the scenarios, the evaluation's config and the one loop that flies any pilot.

``flight`` sits on the simulator (``protocol`` <- ``sim_server`` <- ``flight``); the pilots themselves (the trained
policy, the planner, the hybrid) are built in ``trainer.pilots`` and flown by ``trainer.fly`` through
:func:`flight.loop.fly_episodes`, whichever command asks: ``trainer.evaluate``, the planner replay of
``trainer.feasibility``, the quick run's learning check, ``benchmarks.validation``, ``benchmarks.pilots_cfd`` and
``benchmarks.fig12``.
"""
