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
"""
