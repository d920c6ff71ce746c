"""Identification: the line model, its Kalman noise and the UAV dynamics from logs or ``frames.csv``.

Pure functions below the commands (``commands.identify`` reads options, calls them and writes
the files); the DMDc and least-squares arithmetic is ``pipeline.identify`` and
``pipeline.identify_dynamics``.

What is identified (issue 5, DESIGN step 2 and 8):

- **Line model** ``s_k+1 = A s_k + B nu_k`` by DMD with control (``pipeline.identify.DMDc``).
  The snapshots are the raw fitted line states ``s = (vx, vy, x0, y0)`` per frame, both lines
  pooled as two snapshot streams (``per_line`` fits one model each); ``nu_k`` is the 6-D
  odometry twist in the chosen input frame. Inputs are logs (the extractor runs here) or the
  ``frames.csv`` of ``pvreplay run`` (columns ``l_* r_*``, ``tw_*``, ``status``, ``t_ns``,
  ``flags``). Only frames whose two lines were both valid enter, as the filter sees them:
  in a ``frames.csv`` a frame flagged ``no_lines`` (a one-sided fit, or a fit outside the
  angle range) splits the data like a missing line.
- **Kalman noise** ``Q``, ``R`` (``pipeline.kalman_noise``): ``R`` from a local polynomial
  smoother's residuals of the measured states, ``Q`` from the one-step prediction residual
  minus the measurement noise it contains; written into ``model.json``. The validation split
  is filtered with them: the innovations' lag-1 autocorrelation says whether the filter is
  consistent (white innovations), and on a log with truth topics (``pvreplay simulate``) the
  filtered lines are scored against the true edges (``pipeline.filter_quality``).
- **UAV dynamics** X1..X19 (``dynamics``) by least squares on odometry and the logged
  velocity references (``pipeline.identify_dynamics``).

Snapshots pair only across consecutive valid frames: an invalid frame, or an interval longer
than ``gap_factor`` times the median frame interval (dropped frames), splits the data into
segments. No resampling happens unless ``dt`` is given: then each segment is linearly
interpolated (states and inputs) onto a uniform grid of step ``dt`` starting at its first frame,
so a model can be fitted at another rate than the camera's; without it the model's ``dt`` is
the median frame interval and the largest deviation from it is reported (``dt_jitter``).

Validation is time-ordered: per input file, the first ``train_fraction`` of its snapshot
pairs (in time) train and the rest validate; the line model is scored on one-step and
``horizon``-step predictions next to persistence (``s_k+h = s_k``), which it must beat.
"""
