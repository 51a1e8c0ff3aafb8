"""Compiles dialects/boatland.xml with pymavlink's own mavgen (an independent code generator) into
the venv's pymavlink/dialects/v20/boatland.py, so that mavutil and mavlogdump take --dialect boatland.

Usage: python gen_dialect.py DIALECTS_DIR
"""
import os
import sys

from pymavlink.generator import mavgen
import pymavlink.dialects.v20 as v20

xml = os.path.join(sys.argv[1], "boatland.xml")
out = os.path.join(os.path.dirname(v20.__file__), "boatland")
opts = mavgen.Opts(out, wire_protocol="2.0", language="Python3", validate=True)
if not mavgen.mavgen(opts, [xml]):
    sys.exit("mavgen failed on " + xml)
import importlib
mod = importlib.import_module("pymavlink.dialects.v20.boatland")
for name, msgid in [("BOATLAND_STATUS", 42100), ("BOATLAND_SIM_TRUTH", 42101), ("BOATLAND_TOUCHDOWN", 42102)]:
    assert getattr(mod, "MAVLINK_MSG_ID_" + name) == msgid, name
assert mod.MAV_CMD_BOATLAND_LANDING == 42100
print("mavgen: compiled", xml, "->", out + ".py")
