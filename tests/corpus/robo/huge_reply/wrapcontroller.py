"""Answers a 16 MB message."""
import zmq

context = zmq.Context()
socket = context.socket(zmq.REP)
socket.bind("ipc://socket")
payload = b"[" + b"0.0, " * (16 << 18) + b"0.0]"
while True:
    socket.recv()
    socket.send(payload)
