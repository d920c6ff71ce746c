"""One module per ``pvreplay`` command, each exposing the library function the CLI and the API call.

| command | function |
| --- | --- |
| ``pvreplay info`` | ``pvreplay.commands.info.inspect_log`` |
| ``pvreplay run`` | ``pvreplay.commands.run.run_logs`` (one log: ``run_log``) |
| ``pvreplay identify`` | ``pvreplay.commands.identify.identify`` |
| ``pvreplay report`` | ``pvreplay.commands.report.write_report`` |
| ``pvreplay simulate`` | ``pvreplay.commands.simulate.simulate`` |

A command module ties the layers below together (``io`` formats, ``pipeline`` algorithms,
``sim`` simulator, ``report`` figures) and writes the command's outputs; ``cli.py`` only
parses, prints and maps errors to exit codes. ``samples`` regenerates the bundled sample
logs (``make samples``) with ``simulate``.

A command module orchestrates and stays under 300 lines (``tests/test_layers.py``): the work
it calls lives below (``identification``, ``experiments``, ``sim``, ``pipeline``, ``io``),
and its longer parts sit beside it: ``run_frames`` (the replay loop), ``run_summary``
(``summary.json``), ``run_pool`` (several logs), ``sweep_grid``, ``sweep_worker``,
``sweep_outputs``.
"""
