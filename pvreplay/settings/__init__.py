"""Each command's configuration schema, declarations only (the mechanism is ``pvreplay.config``).

``pipeline``: the replay pipeline (``run``, ``identify``, the closed loop of ``simulate``);
``simulate``: the simulator. A new key is declared once, in its section here.
"""
