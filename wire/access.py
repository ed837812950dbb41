"""Who may do what: the three roles, their credentials and Zenoh's access control for them.

A coordinator that listens beyond loopback is secure by default: it makes one
credential per role (Zenoh user/password), writes them as Zenoh config files
that ``-c FILE`` takes, in a private directory next to the store, and runs its
router session with Zenoh's own access control:

============  ==============================================================
role          may
============  ==============================================================
coordinator   everything under ``wsweep/**`` (its own session: Zenoh does not
              check a router's local session; no other identity may serve)
worker        query lease, renew, result, release; hold a liveliness token
              under ``wsweep/workers/*``; subscribe to ``wsweep/wake``
user          query submit, status, results, job, manage (cancel, pause, resume, retry, delete), extend;
              subscribe to ``wsweep/ended/*``
============  ==============================================================

Everything else is denied (``default_permission: deny``), so nobody but the
coordinator can declare a queryable (no query hijack), publish, sniff with a
wildcard subscription, or see other workers' tokens; a client without valid
credentials cannot connect at all.  A denied query ends at once with no reply.
Denial needs egress rules too: replies and the wake and ended puts leave the router.

A coordinator given a namespace (``--namespace lab-a``) keys its rules under it
(``lab-a/wsweep/lease``: Zenoh checks the keys as they travel, prefixed), and its
role files carry it, so its workers and users join it with ``-c FILE`` alone.
"""

from __future__ import annotations

import json
import os
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from wire import protocol as p

ROLES = ("coordinator", "worker", "user")
WORKER_QUERIES = (p.KEY_LEASE, p.KEY_RENEW, p.KEY_RESULT, p.KEY_RELEASE)
USER_QUERIES = (p.KEY_SUBMIT, p.KEY_STATUS, p.KEY_RESULTS, p.KEY_JOB, p.KEY_MANAGE, p.KEY_EXTEND)


def access_control(namespace: str | None = None) -> dict[str, Any]:
    """Zenoh's ``access_control`` section for the coordinator's router: each role its part (of the
    keys under ``namespace``, if given)."""
    prefix = "" if namespace is None else f"{namespace}/"

    def rule(rule_id: str, flow: str, message: str, keys: tuple[str, ...]) -> dict[str, Any]:
        return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": [message],
                "key_exprs": [prefix + key for key in keys]}

    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [
            rule("worker_query", "ingress", "query", WORKER_QUERIES),
            rule("worker_reply", "egress", "reply", WORKER_QUERIES),
            rule("worker_token", "ingress", "liveliness_token", (f"{p.KEY_WORKERS}/*",)),
            rule("worker_wake", "ingress", "declare_subscriber", (p.KEY_WAKE,)),
            rule("worker_wake_put", "egress", "put", (p.KEY_WAKE,)),
            rule("user_query", "ingress", "query", USER_QUERIES),
            rule("user_reply", "egress", "reply", USER_QUERIES),
            rule("user_ended", "ingress", "declare_subscriber", (f"{p.KEY_ENDED}/*",)),
            rule("user_ended_put", "egress", "put", (f"{p.KEY_ENDED}/*",)),
        ],
        "subjects": [{"id": "worker", "usernames": ["worker"]}, {"id": "user", "usernames": ["user"]}],
        "policies": [
            {"id": "worker_policy", "subjects": ["worker"],
             "rules": ["worker_query", "worker_reply", "worker_token", "worker_wake", "worker_wake_put"]},
            {"id": "user_policy", "subjects": ["user"],
             "rules": ["user_query", "user_reply", "user_ended", "user_ended_put"]},
        ],
    }


@dataclass(frozen=True)
class Credentials:
    """The private directory of a secure cluster: one Zenoh config file per role."""

    directory: Path

    def config(self, role: str) -> Path:
        return self.directory / f"{role}.json5"

    @property
    def dictionary(self) -> Path:
        return self.directory / "credentials.txt"


def ensure_credentials(directory: str | Path, namespace: str | None = None) -> Credentials:
    """The credentials in ``directory``, made there (mode 0700, files 0600) if they are not yet.

    The passwords are made once and kept: restarting the coordinator keeps every worker's and
    user's file valid.  The files are written anew at every start from them and ``namespace``
    (the same text while it stays the same), so the coordinator's access control is always this
    wsweep's, and the role files name the coordinator's namespace.
    """
    creds = Credentials(Path(directory).resolve())
    creds.directory.mkdir(mode=0o700, parents=True, exist_ok=True)
    os.chmod(creds.directory, 0o700)
    passwords = _read_passwords(creds.dictionary)
    if set(passwords) != set(ROLES):
        passwords = {role: secrets.token_urlsafe(24) for role in ROLES}
        _write_private(creds.dictionary, "".join(f"{role}:{passwords[role]}\n" for role in ROLES))
    router = {
        "mode": "router",
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"user": "coordinator", "password": passwords["coordinator"],
                                          "dictionary_file": str(creds.dictionary)}}},
        "access_control": access_control(namespace),
    }
    _write_private(creds.config("coordinator"), json.dumps(router, indent=2) + "\n")
    named = {} if namespace is None else {"namespace": namespace}
    for role in ("worker", "user"):
        client = {
            "mode": "client",
            "scouting": {"multicast": {"enabled": False}},
            "transport": {"auth": {"usrpwd": {"user": role, "password": passwords[role]}}},
            **named,
        }
        _write_private(creds.config(role), json.dumps(client, indent=2) + "\n")
    return creds


def _read_passwords(path: Path) -> dict[str, str]:
    """The ``user:password`` lines of a dictionary file (none if it does not exist)."""
    if not path.exists():
        return {}
    pairs = (line.split(":", 1) for line in path.read_text(encoding="utf-8").splitlines() if ":" in line)
    return {user.strip(): password.strip() for user, password in pairs}


def _write_private(path: Path, text: str) -> None:
    """Write a file only its owner may read, replacing it whole."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)
    os.replace(tmp, path)


def is_loopback(endpoint: str) -> bool:
    """Whether a Zenoh endpoint (``tcp/127.0.0.1:7447``) listens on loopback only."""
    _, _, address = endpoint.partition("/")
    host = address.rsplit(":", 1)[0].strip("[]")
    return host in ("localhost", "::1") or host.startswith("127.")
