"""Reads a .tlog written by boatland's link with pymavlink's mavutil (the reader mavlogdump uses)
and prints the message count per type as JSON.

Usage: python tlog_count.py FILE.tlog
"""
import collections
import json
import os
import sys

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

log = mavutil.mavlink_connection(sys.argv[1], dialect="boatland")
counts = collections.Counter()
while True:
    msg = log.recv_match()
    if msg is None:
        break
    counts[msg.get_type()] += 1
print(json.dumps(counts))
