"""ROS messages into pvreplay's frozen records (``decoder``), on the one type store (``typestore``)."""
