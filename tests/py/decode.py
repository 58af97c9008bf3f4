"""Decodes a file of MAVLink frames with pymavlink and prints one JSON object
per message (every field, plus the header's system, component and version).

usage: decode.py FRAMES.bin
"""

import json
import os
import sys

os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

data = open(sys.argv[1], "rb").read()
parser = mavlink2.MAVLink(None)
parser.robust_parsing = False
out = []
for msg in parser.parse_buffer(data) or []:
    # NaN ("use the current value" in COMMAND_LONG) is not JSON: spell it
    d = {k: ("NaN" if isinstance(v, float) and v != v else v) for k, v in msg.to_dict().items()}
    d["_srcSystem"] = msg.get_srcSystem()
    d["_srcComponent"] = msg.get_srcComponent()
    d["_v2"] = msg.get_msgbuf()[0] == 0xFD
    out.append(d)
print(json.dumps(out))
