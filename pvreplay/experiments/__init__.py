"""The paper's experiments (Sec. III) as closed-loop flights of the simulator, and their results.

``definitions`` says what is flown (``flight_specs``: ``pvreplay simulate`` keys per flight) and
flies one (``fly_spec``); ``results`` turns the flights into the numbers of ``results.json``.
``commands.reproduce`` flies them in a pool and writes the files.

Every experiment is a set of closed-loop flights of the simulator (``pvreplay.sim.engine.fly``:
the rendered RGB-D frames through the whole pipeline, its command flying the UAV, nothing
written but the numbers), described here only by ``pvreplay simulate`` keys:

* ``w_selection`` (paper Fig. 5): ``servo.W = I`` against the paper's ``diag(1,1,1,50,50,1)``,
  ``vx_max`` 1 m/s, ``eta_zd`` 3 m; under the NMPC (the proposal) and under the servo alone;
* ``workspace`` (Fig. 6): ``eta_zd`` 5 m, above the NMPC's 4.5 m ceiling, servo alone against
  servo + NMPC, each also with eq. 6 as printed (``servo.vz_feedback = none``);
* ``eight_flights`` (Fig. 9): eight servo + NMPC flights from different offsets, yaws and
  heights, ``vx_max`` 0.5 m/s, ``eta_zd`` 3 m, ``K = diag(300, 0.8)``; their ``frames.csv`` go
  to ``OUT/eight_flights/<n>/`` and through ``pvreplay report`` (per-time mean/std);
* ``runtime_ms`` (Table 3): the stage timings of every frame flown;
* ``input_cost`` (beyond the paper): ``nmpc.input_cost`` rate / steady_state / absolute, each
  also with the plant's X10 scaled by 0.8 and 1.25 against an unchanged NMPC model.

``--quick`` flies the same experiments shortened (fewer and shorter flights, same keys) for
the tests. The flights run in a pool of processes; ``results.json``, the figures and
``reproduction.md`` (the paper's value beside pvreplay's) are written into ``--out``.
"""
