"""Writers: logs in every container format (``simulate``, tests) and the annotated MCAP."""
