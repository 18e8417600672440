"""Independent clients for tests/plant.rs: pymodbus for the Modbus TCP server,
paho-mqtt for the MQTT link. Nothing here comes from the project's code.

  modbus PORT [--write-job N --write-scheme S]   one probe, a JSON object on stdout
  collect PORT TOPIC CLIENT_ID OUT STOP_FILE     persistent-session subscriber: one
                                                 JSON line per message into OUT (and
                                                 {"subscribed": true} at each SUBACK)
                                                 until STOP_FILE appears
  retained PORT TOPIC                            the retained message of TOPIC, JSON
"""

import json
import os
import socket
import sys
import time

from pymodbus.client import ModbusTcpClient


def regs(rr):
    if rr.isError():
        return {"exception": getattr(rr, "exception_code", None)}
    return {"ok": True, "registers": list(getattr(rr, "registers", None) or [])}


def u32(hi, lo):
    return (hi << 16) | lo


def i32(hi, lo):
    v = u32(hi, lo)
    return v - (1 << 32) if v & 0x80000000 else v


def modbus(port, write_job=None, write_scheme=None):
    c = ModbusTcpClient("127.0.0.1", port=port, timeout=3, retries=1)
    assert c.connect(), "cannot connect"
    out = {"heartbeats": []}
    for _ in range(4):
        rr = c.read_input_registers(0, count=1)
        out["heartbeats"].append(rr.registers[0])
        time.sleep(0.15)
    r = c.read_input_registers(0, count=18).registers
    out["input"] = r
    out["status_bits"] = r[1]
    out["welds"] = u32(r[2], r[3])
    out["last_welded_plus_one"] = u32(r[4], r[5])
    out["under_tip_plus_one"] = u32(r[6], r[7])
    out["tip_in_plate_mm"] = [i32(r[8 + 2 * k], r[9 + 2 * k]) / 100.0 for k in range(3)]
    out["sigma_mm"] = r[14] / 100.0
    out["work_angle_cdeg"] = r[15]
    out["work_angle_sigma_cdeg"] = r[16]
    out["last_weld_verdict"] = r[17]
    out["read_past_end"] = regs(c.read_input_registers(17, count=2))
    out["holding"] = regs(c.read_holding_registers(100, count=4))
    if write_job is not None:
        out["write_job"] = regs(c.write_registers(102, [write_job >> 16, write_job & 0xFFFF]))
    if write_scheme is not None:
        out["write_scheme"] = regs(c.write_register(100, write_scheme))
    else:
        out["write_scheme"] = regs(c.write_register(100, 1))
    out["read_9999"] = regs(c.read_input_registers(9999, count=1))
    out["read_holding_after"] = regs(c.read_holding_registers(100, count=4))
    # A malformed frame (protocol id 7) closes that connection only.
    raw = socket.create_connection(("127.0.0.1", port), timeout=3)
    raw.sendall(bytes([0, 1, 0, 7, 0, 6, 1, 4, 0, 0, 0, 1]))
    try:
        closed = raw.recv(64) == b""
    except ConnectionResetError:
        closed = True
    except socket.timeout:
        closed = False
    raw.close()
    out["malformed_closed"] = closed
    out["after_malformed"] = regs(c.read_input_registers(0, count=2))
    c.close()
    print(json.dumps(out))


def secure(c):
    """Credentials and TLS from the environment (PLANT_MQTT_USERNAME,
    PLANT_MQTT_PASSWORD, PLANT_MQTT_CA), when set."""
    if os.environ.get("PLANT_MQTT_USERNAME"):
        c.username_pw_set(os.environ["PLANT_MQTT_USERNAME"], os.environ.get("PLANT_MQTT_PASSWORD"))
    if os.environ.get("PLANT_MQTT_CA"):
        c.tls_set(ca_certs=os.environ["PLANT_MQTT_CA"])


def collect(port, topic, client_id, out_path, stop_file):
    import paho.mqtt.client as mqtt

    out = open(out_path, "a", buffering=1)
    c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=client_id, clean_session=False)
    c.reconnect_delay_set(min_delay=0.2, max_delay=1)

    def on_connect(client, userdata, flags, reason_code, properties):
        client.subscribe(topic, qos=1)
        out.write(json.dumps({"connected": True, "session_present": bool(flags.session_present)}) + "\n")

    def on_subscribe(client, userdata, mid, reason_code_list, properties):
        # The subscription is in force from here on (SUBACK), not at CONNACK.
        out.write(json.dumps({"subscribed": True}) + "\n")

    def on_message(client, userdata, msg):
        try:
            payload = json.loads(msg.payload)
        except ValueError:
            payload = None
        out.write(json.dumps({"topic": msg.topic, "retain": bool(msg.retain), "payload": payload}) + "\n")

    c.on_connect = on_connect
    c.on_subscribe = on_subscribe
    c.on_message = on_message
    secure(c)
    while True:
        try:
            c.connect("127.0.0.1", port, keepalive=5)
            break
        except OSError:
            time.sleep(0.2)
    c.loop_start()
    while not os.path.exists(stop_file):
        time.sleep(0.1)
    c.loop_stop()
    c.disconnect()
    out.close()


def retained(port, topic):
    import paho.mqtt.client as mqtt

    got = []
    c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, clean_session=True)
    c.on_connect = lambda client, u, f, rc, p: client.subscribe(topic, qos=1)
    c.on_message = lambda client, u, msg: got.append(
        {"topic": msg.topic, "retain": bool(msg.retain), "payload": json.loads(msg.payload)}
    )
    c.connect("127.0.0.1", port, keepalive=5)
    c.loop_start()
    deadline = time.time() + 5
    while not got and time.time() < deadline:
        time.sleep(0.05)
    c.loop_stop()
    c.disconnect()
    print(json.dumps(got[0] if got else None))


if __name__ == "__main__":
    mode, args = sys.argv[1], sys.argv[2:]
    if mode == "modbus":
        port = int(args[0])
        job = scheme = None
        if "--write-job" in args:
            job = int(args[args.index("--write-job") + 1])
        if "--write-scheme" in args:
            scheme = int(args[args.index("--write-scheme") + 1])
        modbus(port, job, scheme)
    elif mode == "collect":
        collect(int(args[0]), args[1], args[2], args[3], args[4])
    elif mode == "retained":
        retained(int(args[0]), args[1])
    else:
        sys.exit(f"unknown mode {mode}")
