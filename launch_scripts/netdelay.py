#!/usr/bin/env python3
"""Delays the packets of one netfilter queue: launch_scripts/multihost.sh's stand-in for
netem where the kernel has no sch_netem (tc reports "Specified qdisc kind is unknown").

    netdelay.py QUEUE DELAY_MS [JITTER_MS]

Binds NFQUEUE QUEUE of this network namespace (iptables ... -j NFQUEUE --queue-num
QUEUE sends packets there) over raw netlink (standard library only) and accepts every
packet DELAY_MS (+ uniform -JITTER_MS..JITTER_MS, at least 0) after it arrived, in the
order of those release times (jittered packets may be reordered, as with netem). Runs
until SIGTERM/SIGINT; prints "ready" on stdout once bound.
"""
import heapq
import os
import random
import select
import signal
import socket
import struct
import sys
import time

NETLINK_NETFILTER = 12
NFNL_SUBSYS_QUEUE = 3
NFQNL_MSG_PACKET, NFQNL_MSG_VERDICT, NFQNL_MSG_CONFIG = 0, 1, 2
NFQA_CFG_CMD, NFQA_CFG_PARAMS = 1, 2
NFQNL_CFG_CMD_BIND = 1
NFQNL_COPY_META = 1
NFQA_PACKET_HDR, NFQA_VERDICT_HDR = 1, 2
NF_ACCEPT = 1
NLM_F_REQUEST = 1
NLMSG_ERROR = 2


def attr(kind, payload):
    length = 4 + len(payload)
    return struct.pack("=HH", length, kind) + payload + b"\0" * ((4 - length % 4) % 4)


def message(queue, msg, attrs, seq):
    body = struct.pack("=BBH", socket.AF_UNSPEC, 0, socket.htons(queue)) + b"".join(attrs)
    kind = (NFNL_SUBSYS_QUEUE << 8) | msg
    return struct.pack("=IHHII", 16 + len(body), kind, NLM_F_REQUEST, seq, 0) + body


def packet_ids(data):
    """The packet ids of the NFQNL_MSG_PACKET messages in one netlink datagram."""
    off = 0
    while off + 16 <= len(data):
        length, kind = struct.unpack_from("=IH", data, off)
        if length < 16:
            break
        if kind == NLMSG_ERROR:
            (err,) = struct.unpack_from("=i", data, off + 16)
            if err != 0:
                sys.exit(f"netdelay: netlink error {err} ({os.strerror(-err)})")
        elif kind == (NFNL_SUBSYS_QUEUE << 8) | NFQNL_MSG_PACKET:
            a = off + 20
            while a + 4 <= off + length:
                alen, akind = struct.unpack_from("=HH", data, a)
                if alen < 4:
                    break
                if akind & 0x7FFF == NFQA_PACKET_HDR:
                    yield struct.unpack_from("!I", data, a + 4)[0]
                a += (alen + 3) & ~3
        off += (length + 3) & ~3


def main():
    if len(sys.argv) not in (3, 4):
        sys.exit(__doc__)
    queue = int(sys.argv[1])
    delay = float(sys.argv[2]) / 1e3
    jitter = float(sys.argv[3]) / 1e3 if len(sys.argv) == 4 else 0.0
    if not (0 <= queue < 65536 and delay >= 0 and jitter >= 0):
        sys.exit("netdelay: QUEUE must be 0..65535, DELAY_MS and JITTER_MS >= 0")
    s = socket.socket(socket.AF_NETLINK, socket.SOCK_RAW, NETLINK_NETFILTER)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    s.bind((0, 0))
    s.send(message(queue, NFQNL_MSG_CONFIG,
                   [attr(NFQA_CFG_CMD, struct.pack("!BBH", NFQNL_CFG_CMD_BIND, 0, 0))], 1))
    s.send(message(queue, NFQNL_MSG_CONFIG,
                   [attr(NFQA_CFG_PARAMS, struct.pack("!IB", 0, NFQNL_COPY_META) + b"\0" * 3)], 2))
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    print("ready", flush=True)
    pending = []  # (release time, tie, packet id)
    tie = 0
    seq = 3
    while not stop:
        now = time.monotonic()
        while pending and pending[0][0] <= now:
            _, _, pid = heapq.heappop(pending)
            s.send(message(queue, NFQNL_MSG_VERDICT,
                           [attr(NFQA_VERDICT_HDR, struct.pack("!II", NF_ACCEPT, pid))], seq))
            seq += 1
        timeout = max(0.0, pending[0][0] - now) if pending else 0.5
        try:
            ready, _, _ = select.select([s], [], [], timeout)
        except InterruptedError:
            continue
        if not ready:
            continue
        data = s.recv(1 << 16)
        now = time.monotonic()
        for pid in packet_ids(data):
            hold = max(0.0, delay + random.uniform(-jitter, jitter))
            heapq.heappush(pending, (now + hold, tie, pid))
            tie += 1
    # Let whatever is still held go at once.
    for _, _, pid in pending:
        s.send(message(queue, NFQNL_MSG_VERDICT,
                       [attr(NFQA_VERDICT_HDR, struct.pack("!II", NF_ACCEPT, pid))], seq))
        seq += 1


if __name__ == "__main__":
    main()
