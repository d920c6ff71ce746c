"""Log containers: ROS 1 bags, ROS 2 bags (sqlite3, mcap) and MCAP files.

Each is a ``LogReader`` (``base``); ``open.open_log`` picks one by content.
"""
