"""MAVLink 2 message signing: the shared key, and the check a vehicle applies to what it obeys.

A signed packet ends with a 13-byte block: link id (1 byte), timestamp (6 bytes, little-endian, in
10 us units since 2015-01-01) and the first 6 bytes of SHA-256(secret_key + the packet up to and
including the timestamp). That is how pymavlink signs (`MAVLink.signing`, `sign_outgoing`).

The check is written here rather than taken from pymavlink's `MAVLink.check_signature` because that
one records a stream's timestamp before it compares the signature, so one forged packet with a high
timestamp would make the real controller's packets look replayed. Here a stream (link id, system,
component) advances only on a good signature, and its timestamps must then strictly increase.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

from rvzcli.core.errors import RvzError

SIGNATURE_BLOCK_LEN = mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN  # 13
_HEX_KEY = re.compile(r"[0-9a-fA-F]{64}")


class SigningKeyError(RvzError):
    pass


def load_signing_key(path: Path) -> bytes:
    """The 32-byte secret key in `path`: 64 hex digits, or else a passphrase whose SHA-256 is the key
    (the key MAVProxy's `signing setup PASSPHRASE` uses)."""
    try:
        text = path.read_text(encoding="utf-8").strip()
    except FileNotFoundError:
        raise SigningKeyError(f"{path}: no such signing key file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SigningKeyError(f"{path}: cannot read the signing key: {exc}") from None
    if not text:
        raise SigningKeyError(f"{path}: the signing key file is empty")
    if _HEX_KEY.fullmatch(text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode("utf-8")).digest()


def signature_timestamp(packet: bytes) -> int:
    """The signing timestamp of a signed MAVLink 2 packet [10 us since 2015-01-01]."""
    return int.from_bytes(packet[-12:-6], "little")


class SignatureCheck:
    """Accepts only MAVLink 2 packets signed with `key`, each newer than the last from its stream."""

    def __init__(self, key: bytes) -> None:
        if len(key) != 32:
            raise SigningKeyError(f"a MAVLink signing key has 32 bytes, got {len(key)}")
        self.key = key
        self._latest: dict[tuple[int, int, int], int] = {}

    def __call__(self, message: mavlink2.MAVLink_message) -> str | None:
        packet = bytes(message.get_msgbuf())
        signed = (packet[0] == mavlink2.PROTOCOL_MARKER_V2
                  and packet[2] & mavlink2.MAVLINK_IFLAG_SIGNED
                  and len(packet) > SIGNATURE_BLOCK_LEN + mavlink2.HEADER_LEN_V2)
        if not signed:
            return "unsigned"
        if hashlib.sha256(self.key + packet[:-6]).digest()[:6] != packet[-6:]:
            return "bad signature"
        stream = (packet[-SIGNATURE_BLOCK_LEN], packet[5], packet[6])
        timestamp = signature_timestamp(packet)
        if timestamp <= self._latest.get(stream, -1):
            return "replayed signature"
        self._latest[stream] = timestamp
        return None
