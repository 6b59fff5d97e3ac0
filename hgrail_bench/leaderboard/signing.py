"""Ledger lines bound to a verifier: each line is signed with the verifier's Ed25519 key
(``cryptography``), and the leaderboard counts a line only when its signature checks against
a public key listed in the committed ``leaderboard/verifiers.json``.

A signature covers the line's canonical JSON (sorted keys, no spaces, ASCII) without its
``signature`` field, so editing any field, adding one or removing one breaks it. The private
key never enters the repository: a verifier keeps it at :data:`DEFAULT_KEY_FILE` (mode 0600),
or CI passes it in :data:`KEY_ENV` (a secret: the PEM text, or the path of a PEM file).
``hgrail-bench verifier keygen`` makes one and prints the entry to list in
``verifiers.json``; ``docs/trust.md`` gives the maintainers' flow.
"""

from __future__ import annotations

import base64
import binascii
import hashlib
import json
import os
import stat
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import date
from pathlib import Path
from typing import Any

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import (
    Ed25519PrivateKey,
    Ed25519PublicKey,
)

from ..errors import UserError

#: where a verifier's private key lives when :data:`KEY_ENV` is not set
DEFAULT_KEY_FILE = Path("~/.config/hgrail-bench/verifier_ed25519.pem")
#: the environment variable that carries the key in CI: the PEM text or a PEM file's path
KEY_ENV = "HGRAIL_BENCH_VERIFIER_KEY"
#: the public keys whose lines count, beside the submissions' folder
VERIFIERS_NAME = "verifiers.json"
SIGNATURE = "signature"
#: the most bytes of ``verifiers.json`` read (a handful of keys is a few hundred bytes)
_MAX_VERIFIERS_BYTES = 1 << 20


@dataclass(frozen=True)
class Verifier:
    """One listed verifier.

    :param name: who or which machine signs (``project-ci``, ``maintainer-amd-epyc``).
    :param key_id: the first 16 hex digits of the SHA-256 of the raw public key.
    :param public_key: the raw 32-byte key, base64.
    """

    name: str
    key_id: str
    public_key: str

    def key(self) -> Ed25519PublicKey:
        return Ed25519PublicKey.from_public_bytes(base64.b64decode(self.public_key))


def key_id(public: Ed25519PublicKey) -> str:
    raw = public.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
    return hashlib.sha256(raw).hexdigest()[:16]


def public_text(public: Ed25519PublicKey) -> str:
    raw = public.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)
    return base64.b64encode(raw).decode()


def canonical(line: Mapping[str, Any]) -> bytes:
    """The bytes a signature covers: the line without its signature, canonical JSON."""
    body = {key: value for key, value in line.items() if key != SIGNATURE}
    return json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True).encode()


def sign(line: Mapping[str, Any], private: Ed25519PrivateKey) -> dict[str, Any]:
    """``line`` with its ``signature``: ``{"key_id", "ed25519"}`` (base64)."""
    value = base64.b64encode(private.sign(canonical(line))).decode()
    return {**line, SIGNATURE: {"key_id": key_id(private.public_key()), "ed25519": value}}


def signer(line: Mapping[str, Any], verifiers: Mapping[str, Verifier]) -> Verifier | None:
    """The listed verifier whose key signed ``line``, or ``None`` (unsigned, unknown key,
    bad signature, or any field edited after signing)."""
    signature = line.get(SIGNATURE)
    if not isinstance(signature, Mapping):
        return None
    found = verifiers.get(str(signature.get("key_id")))
    value = signature.get("ed25519")
    if found is None or not isinstance(value, str):
        return None
    try:
        found.key().verify(base64.b64decode(value, validate=True), canonical(line))
    except (InvalidSignature, binascii.Error, ValueError):
        return None
    return found


def verifiers_path(submissions_dir: Path) -> Path:
    """``verifiers.json`` of a leaderboard: beside its ``submissions/`` folder."""
    return submissions_dir.parent / VERIFIERS_NAME


def read_verifiers(path: Path) -> dict[str, Verifier]:
    """The listed verifiers by key id (none when the file does not exist); a malformed file
    is a one-line UserError."""
    if not path.is_file():
        return {}
    try:
        if path.stat().st_size > _MAX_VERIFIERS_BYTES:
            raise ValueError("too large")
        data = json.loads(path.read_text())
        listed = {}
        for item in data["verifiers"]:
            entry = Verifier(str(item["name"]), "", str(item["public_key"]))
            listed[key_id(entry.key())] = Verifier(
                entry.name, key_id(entry.key()), entry.public_key
            )
    except (OSError, ValueError, KeyError, TypeError, RecursionError, binascii.Error) as error:
        raise UserError(f"{path}: not a list of verifiers ({type(error).__name__})") from None
    return listed


def _inside_checkout(path: Path) -> bool:
    return any((folder / ".git").exists() for folder in path.resolve().parents)


def key_file() -> Path:
    return DEFAULT_KEY_FILE.expanduser()


def load_private_key() -> Ed25519PrivateKey | None:
    """The verifier's key: :data:`KEY_ENV` (PEM text or a path), else
    :data:`DEFAULT_KEY_FILE`; ``None`` when neither exists (lines are then written unsigned,
    and do not rank). A key that exists but cannot be read is a one-line UserError."""
    given = os.environ.get(KEY_ENV, "").strip()
    if given.startswith("-----BEGIN"):
        pem, where = given.encode(), f"${KEY_ENV}"
    else:
        path = Path(given).expanduser() if given else key_file()
        if not path.is_file():
            if given:
                raise UserError(f"${KEY_ENV} names {path}, which is not a file")
            return None
        pem, where = path.read_bytes(), str(path)
    try:
        key = serialization.load_pem_private_key(pem, password=None)
    except (ValueError, TypeError):
        raise UserError(f"{where}: not a PEM private key") from None
    if not isinstance(key, Ed25519PrivateKey):
        raise UserError(f"{where}: not an Ed25519 key")
    return key


def generate_key(path: Path, name: str) -> dict[str, str]:
    """Write a new private key to ``path`` (0600; never inside a git checkout, so it cannot
    be committed) and return the ``verifiers.json`` entry of its public key."""
    path = path.expanduser()
    if path.exists():
        raise UserError(f"{path} exists: a verifier keeps one key (delete it to replace it)")
    if _inside_checkout(path):
        raise UserError(f"{path} is inside a git checkout: a private key never enters one")
    private = Ed25519PrivateKey.generate()
    pem = private.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, stat.S_IRUSR | stat.S_IWUSR)
    with os.fdopen(fd, "wb") as handle:
        handle.write(pem)
    return entry_of(private.public_key(), name)


def entry_of(public: Ed25519PublicKey, name: str) -> dict[str, str]:
    """The ``verifiers.json`` entry of ``public``."""
    return {
        "name": name,
        "public_key": public_text(public),
        "key_id": key_id(public),
        "added": date.today().isoformat(),
    }


def add_verifier(path: Path, entry: Mapping[str, str]) -> None:
    """List ``entry`` in ``verifiers.json`` at ``path`` (created when missing)."""
    listed: list[Any] = []
    if path.is_file():
        read_verifiers(path)  # refuse to extend a malformed file
        listed = json.loads(path.read_text())["verifiers"]
    if any(item["public_key"] == entry["public_key"] for item in listed):
        return
    text = json.dumps({"verifiers": [*listed, dict(entry)]}, indent=1) + "\n"
    path.write_text(text)


def signed_lines(
    lines: Sequence[Mapping[str, Any]], verifiers: Mapping[str, Verifier]
) -> list[dict[str, Any]]:
    """The lines whose signature checks against a listed verifier, each with ``verifier``
    (the signer's name) added; every other line is left out."""
    kept = []
    for line in lines:
        found = signer(line, verifiers)
        if found is not None:
            kept.append({**line, "verifier": found.name})
    return kept
