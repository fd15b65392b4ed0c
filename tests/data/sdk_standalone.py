"""Talks to a Dynamixel bus with dynamixel_sdk only, the way ROBOTIS's examples do.

Usage: python sdk_standalone.py DEVICE BAUD ID [ID ...]
"""

import sys
import time

from dynamixel_sdk import COMM_SUCCESS, GroupSyncRead, GroupSyncWrite, PacketHandler, PortHandler

ADDR_TORQUE_ENABLE, ADDR_GOAL_POSITION, ADDR_PRESENT_POSITION = 64, 116, 132

device, baud, ids = sys.argv[1], int(sys.argv[2]), [int(a) for a in sys.argv[3:]]
port = PortHandler(device)
packet = PacketHandler(2.0)
if not port.openPort() or not port.setBaudRate(baud):
    sys.exit("cannot open the port")
for dxl_id in ids:
    model, result, error = packet.ping(port, dxl_id)
    if result != COMM_SUCCESS:
        sys.exit(f"ping {dxl_id}: {packet.getTxRxResult(result)}")
    print(f"[ID:{dxl_id:03d}] ping succeeded, model number {model}")
    result, error = packet.write1ByteTxRx(port, dxl_id, ADDR_TORQUE_ENABLE, 1)
    if result != COMM_SUCCESS or error != 0:
        sys.exit(f"torque {dxl_id}: {packet.getTxRxResult(result)} {packet.getRxPacketError(error)}")
writer = GroupSyncWrite(port, packet, ADDR_GOAL_POSITION, 4)
for dxl_id in ids:
    goal = 2048 + 40 * dxl_id
    writer.addParam(dxl_id, [goal & 0xFF, (goal >> 8) & 0xFF, (goal >> 16) & 0xFF, (goal >> 24) & 0xFF])
if writer.txPacket() != COMM_SUCCESS:
    sys.exit("sync write failed")
reader = GroupSyncRead(port, packet, ADDR_PRESENT_POSITION, 4)
for dxl_id in ids:
    reader.addParam(dxl_id)
deadline = time.monotonic() + 10.0
while time.monotonic() < deadline:  # until every servo has arrived (the simulated servos move in real time)
    if reader.txRxPacket() != COMM_SUCCESS:
        sys.exit("sync read failed")
    present = {i: reader.getData(i, ADDR_PRESENT_POSITION, 4) for i in ids}
    if all(abs(present[i] - (2048 + 40 * i)) <= 2 for i in ids):
        break
print("present positions:", " ".join(f"{i}:{present[i]}" for i in ids))
port.closePort()
