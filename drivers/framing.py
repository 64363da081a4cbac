"""Fixed-size frame cutting with resync, shared by the RPLIDAR node/capsule and LD06 decoders.

A stream of fixed-size frames is cut vectorised: once aligned, every whole frame in the buffer is
checked at once and the run of good ones kept; at the first bad frame the decoder counts a resync
and hunts for the next trustworthy frame start. Codec-specific parts come in as functions.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from drivers.stats import FrameStats

U8Array = npt.NDArray[np.uint8]
BoolArray = npt.NDArray[np.bool_]


class FixedFramer:
    """Cuts bytes into runs of consecutive good fixed-size frames. Never raises on bad bytes.

    Args:
        size: bytes per frame.
        frames_ok: rows (k, size) → (k,) True where a frame is good (sync bits, checksum, …).
        hunt: (buffer, from) → offset of the next frame start worth trusting, or −1 when the
            buffer holds none yet.
        lookahead: bytes `hunt` needs past a candidate start; that many minus one are kept when
            it finds nothing, since they may begin a frame.
        has_header: rows (k, size) → (k,) True where the header is well formed, so that a bad
            frame with a good header counts as a checksum failure rather than lost framing.
        stats: the decoder's counters (frames are counted by the decoder, which knows what it
            keeps).
    """

    def __init__(
        self,
        size: int,
        frames_ok: Callable[[U8Array], BoolArray],
        hunt: Callable[[U8Array, int], int],
        stats: FrameStats,
        *,
        lookahead: int | None = None,
        has_header: Callable[[U8Array], BoolArray] | None = None,
    ) -> None:
        self.size = size
        self._frames_ok = frames_ok
        self._hunt = hunt
        self._lookahead = size if lookahead is None else lookahead
        self._has_header = has_header
        self.stats = stats
        self._buf = bytearray()
        self._synced = False

    def reset(self) -> None:
        """Drop partial data and alignment (counters are kept)."""
        self._buf.clear()
        self._synced = False

    def feed(self, data: bytes | bytearray) -> list[U8Array]:
        """Append `data`; return the runs of good frames now complete, as (k, size) arrays.

        Consecutive runs are separated by a resync (a lost or bad frame between them): decoders
        that chain frames (RPLIDAR capsules interpolate into the next one) must not bridge them.
        The first run continues the last run of the previous call when no resync came between.
        """
        self._buf += data
        arr = np.frombuffer(bytes(self._buf), np.uint8)
        n_bytes, size, stats = arr.shape[0], self.size, self.stats
        pos = 0
        runs: list[U8Array] = []
        while True:
            if not self._synced:
                found = self._hunt(arr, pos)
                if found < 0:
                    skip = max(0, n_bytes - self._lookahead + 1 - pos)
                    stats.bytes_skipped += skip
                    pos += skip
                    break
                stats.bytes_skipped += found - pos
                pos = found
                self._synced = True
            count = (n_bytes - pos) // size
            if count == 0:
                break
            rows = arr[pos : pos + count * size].reshape(count, size)
            ok = self._frames_ok(rows)
            good = count if bool(ok.all()) else int(np.argmin(ok))
            if good:
                runs.append(rows[:good])
            pos += good * size
            if good == count:
                break
            if self._has_header is not None and bool(self._has_header(rows[good : good + 1])[0]):
                stats.bad_checksum += 1
            stats.resyncs += 1
            self._synced = False
            runs.append(rows[:0])  # an empty run marks the break
        del self._buf[:pos]
        return runs

    def __len__(self) -> int:
        """Bytes buffered, waiting for the rest of a frame."""
        return len(self._buf)
