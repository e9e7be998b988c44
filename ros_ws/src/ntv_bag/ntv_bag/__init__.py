"""rosbag2 bags for the whole stack: typestore, QoS, writer, reader, recovery, and the
recorder and player nodes. Depends on no other ntv package but the message definitions."""
