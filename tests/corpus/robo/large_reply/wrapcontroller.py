"""Answers a valid list padded with whitespace to 200 KB: more than a reply may be."""
import json

import zmq

context = zmq.Context()
socket = context.socket(zmq.REP)
socket.bind("ipc://socket")
while True:
    message = json.loads(socket.recv())
    body = json.dumps([0.0] * message["d_control"]).encode()
    socket.send(body[:-1] + b" " * (200 << 10) + b"]")
