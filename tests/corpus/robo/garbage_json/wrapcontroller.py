"""Answers bytes that are not JSON."""
import zmq

context = zmq.Context()
socket = context.socket(zmq.REP)
socket.bind("ipc://socket")
while True:
    socket.recv()
    socket.send(b"\x00\xffthis is { not json")
