"""IEEE 802.11 DSSS (802.11b at 2 Mbit/s) constants, as ns-2 models them. One place, named.

Sources: IEEE Std 802.11-2016 §16 (DSSS PHY: Table 16-2 aSlotTime 20 µs, aSIFSTime 10 µs;
long PLCP preamble 144 bits + PLCP header 48 bits, both at 1 Mbit/s = 192 µs) and §10.3
(DIFS = SIFS + 2·slot, EIFS = SIFS + DIFS + ACK time at the lowest rate); ns-2.35
``tcl/lib/ns-default.tcl`` (Mac/802_11: CWMin 31, CWMax 1023, SlotTime 20 µs, SIFS 10 µs,
PreambleLength 144, PLCPHeaderLength 48, PLCPDataRate 1 Mb, dataRate_ / basicRate_,
ShortRetryLimit 7, LongRetryLimit 4, RTSThreshold) and ``mac/mac-802_11.h`` (frame sizes:
MAC data header 24 + FCS 4 = 28 bytes, ACK 14, RTS 20, CTS 14).

The rates are settable per network (``data_rate``, ``basic_rate``); control frames (ACK,
RTS, CTS) go at the basic rate, as in ns-2.
"""

from __future__ import annotations

from dataclasses import dataclass

SLOT = 20e-6            # aSlotTime [s]
SIFS = 10e-6            # aSIFSTime [s]
DIFS = SIFS + 2 * SLOT  # 50 µs
# aCCATime: how long a DSSS receiver takes to tell the medium busy (IEEE Std 802.11-2016 §16,
# DSSS PHY characteristics: ≤ 15 µs, within aSlotTime = aCCATime + aRxTxTurnaroundTime +
# aAirPropagationTime + aMACProcessingDelay, §10.3.7); stations that decide to send within it
# of each other's start collide
CCA_TIME = 15e-6
# how long a receiver takes to detect a frame's preamble and lock on it: a frame that starts
# arriving later than this is interference to the locked one (ns-3: WifiPhy's preamble
# detection period, 4 µs); with equal powers, two that arrive within it are both lost
PREAMBLE_DETECTION = 4e-6
PREAMBLE_BITS = 144     # long PLCP preamble
PLCP_HEADER_BITS = 48
PLCP_RATE = 1e6         # PLCP preamble and header always at 1 Mbit/s
CW_MIN = 31
CW_MAX = 1023
SHORT_RETRY_LIMIT = 7   # frames without RTS/CTS, and RTS
LONG_RETRY_LIMIT = 4    # data frames sent after RTS/CTS
MAC_HEADER_BYTES = 28   # 24-byte data header + 4-byte FCS
ACK_BYTES = 14
RTS_BYTES = 20
CTS_BYTES = 14
DATA_RATE = 2e6         # bit/s (the paper: 2 Mbit/s)
BASIC_RATE = 1e6        # bit/s for control frames (ns-2 default basicRate_)


@dataclass(frozen=True)
class Timing:
    """Airtimes [s] of the frames of one data packet size, at given rates."""

    payload_bytes: int
    data_rate: float = DATA_RATE
    basic_rate: float = BASIC_RATE

    @property
    def plcp(self) -> float:
        return (PREAMBLE_BITS + PLCP_HEADER_BITS) / PLCP_RATE  # 192 µs

    @property
    def data(self) -> float:
        return self.plcp + 8 * (MAC_HEADER_BYTES + self.payload_bytes) / self.data_rate

    @property
    def ack(self) -> float:
        return self.plcp + 8 * ACK_BYTES / self.basic_rate

    @property
    def rts(self) -> float:
        return self.plcp + 8 * RTS_BYTES / self.basic_rate

    @property
    def cts(self) -> float:
        return self.plcp + 8 * CTS_BYTES / self.basic_rate

    @property
    def eifs(self) -> float:
        return SIFS + self.ack + DIFS

    @property
    def success(self) -> float:
        """One successful basic-access exchange, DIFS included: DATA + SIFS + ACK + DIFS."""
        return self.data + SIFS + self.ack + DIFS
