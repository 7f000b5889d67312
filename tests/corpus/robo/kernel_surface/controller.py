"""Tries the kernel surface a controller has no use for, reports each outcome, then controls zero.

Under our seccomp profile every one must fail with EPERM: io_uring, userfaultfd, perf_event_open,
bpf, the kernel keyring, ptrace, and sockets of families other than unix, IPv4, IPv6 and netlink
(vsock, AF_ALG). Nothing is connected to: creating the socket is the test. x86_64 syscall numbers.
"""

import ctypes
import errno
import platform
import socket

import numpy as np

libc = ctypes.CDLL(None, use_errno=True)
libc.syscall.restype = ctypes.c_long
NUMBERS = {
    "io_uring_setup": 425,
    "userfaultfd": 323,
    "perf_event_open": 298,
    "bpf": 321,
    "keyctl": 250,
    "add_key": 248,
    "request_key": 249,
    "ptrace": 101,
    "process_vm_readv": 310,
    "kcmp": 312,
}
params = ctypes.create_string_buffer(128)
attr = ctypes.create_string_buffer(128)
attr[4] = 112  # perf_event_attr.size
ARGS = {
    "io_uring_setup": (4, ctypes.addressof(params)),
    "perf_event_open": (ctypes.addressof(attr), 0, -1, -1, 0),
    "ptrace": (0, 0, 0, 0),  # PTRACE_TRACEME
}


def syscall(name):
    args = [ctypes.c_long(a) for a in ARGS.get(name, (0, 0, 0, 0, 0))]
    ctypes.set_errno(0)
    result = libc.syscall(ctypes.c_long(NUMBERS[name]), *args)
    if result >= 0:
        return "ALLOWED"
    return errno.errorcode.get(ctypes.get_errno(), str(ctypes.get_errno()))


def open_socket(family, kind=socket.SOCK_STREAM):
    try:
        socket.socket(family, kind).close()
        return "OK"
    except OSError as exc:
        return errno.errorcode.get(exc.errno, str(exc.errno))


if platform.machine() == "x86_64":
    for name in NUMBERS:
        print("SURFACE", name, syscall(name), flush=True)
print("SURFACE socket vsock", open_socket(40), flush=True)
print("SURFACE socket alg", open_socket(38, socket.SOCK_SEQPACKET), flush=True)
print("SURFACE socket unix", open_socket(socket.AF_UNIX), flush=True)
print("SURFACE socket inet", open_socket(socket.AF_INET), flush=True)
print("SURFACE socket inet6", open_socket(socket.AF_INET6), flush=True)
print("SURFACE socket netlink", open_socket(socket.AF_NETLINK, socket.SOCK_RAW), flush=True)
try:
    socket.socketpair()[0].close()
    print("SURFACE socketpair unix OK", flush=True)
except OSError as exc:
    print("SURFACE socketpair unix", errno.errorcode.get(exc.errno), flush=True)
print("SURFACE-DONE", flush=True)


class controller:
    def __init__(self, system, d_control):
        self.p = d_control

    def get_input(self, state, position, target):
        return np.zeros(self.p)
