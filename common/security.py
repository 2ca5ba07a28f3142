"""ZeroMQ CURVE authentication and encryption (zmq.auth).

`doomfleet keys OUT` writes one folder per machine role:

    OUT/learner/    learner.key, learner.key_secret, authorized/ (the public keys it accepts)
    OUT/policy/     policy.key, policy.key_secret, authorized/ (the clients'): `doomfleet serve --keys`
    OUT/actor1/     actor1.key_secret, learner.key     (copy to an actor machine)
    OUT/client1/    client1.key_secret, learner.key, policy.key   (copy to a PolicyClient machine)

The learner (`--service.keys OUT/learner`) makes every bound socket a CURVE server and accepts
only peers whose public key is in `authorized/`: on its own three sockets the actors' keys, on
the policy service's those and the clients' (a key file whose name starts with `client`); a peer without a listed key completes no
handshake, so it receives nothing and nothing it sends is read. Plain sockets stay available on
loopback; binding beyond loopback without keys needs `--service.insecure true`. `doomfleet serve`
has a pair of its own (OUT/policy), so a policy service's host never holds the learner's secret
key, and could not pose as the learner to actors; its clients name it with policy.key
(`PolicyClient(..., keys=OUT/client1, server_key="policy.key")`).
"""
from __future__ import annotations

import glob
import ipaddress
import os
import re
import shutil
from dataclasses import dataclass

import zmq
import zmq.auth
from zmq.auth.thread import ThreadAuthenticator


# ZAP domains: which keys a bound socket admits (authenticator)
ACTORS = "doomfleet-actors"  # the learner's control, experience and weights sockets
CLIENTS = "doomfleet-clients"  # the policy service's


class KeysError(ValueError):
    """Keys that cannot be used; the message says which file and what to do."""


@dataclass(frozen=True)
class ServerKeys:
    public: bytes
    secret: bytes
    authorized: str  # folder of accepted public keys


@dataclass(frozen=True)
class ClientKeys:
    public: bytes
    secret: bytes
    server: bytes  # the learner's public key


def is_loopback(host: str) -> bool:
    if host in ("localhost",):
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def make_keys(out: str, actors: int = 1, clients: int = 1, add: bool = False) -> list:
    """Key pairs for a learner, `actors` actors and `clients` policy clients; returns the
    folders written. add: OUT/learner exists; keep its key and add pairs numbered after the
    ones its authorized/ lists (a new client: then give the learner the new public key)."""
    learner = os.path.join(out, "learner")
    authorized = os.path.join(learner, "authorized")
    policy = os.path.join(out, "policy")  # `doomfleet serve`'s own pair: it never holds the learner's secret
    if add:
        lpub = os.path.join(learner, "learner.key")
        if not os.path.isfile(lpub) or not os.path.isdir(authorized):
            raise KeysError(f"{out} holds no learner keys to add to (OUT/learner/learner.key and authorized/); "
                            f"make them with `doomfleet keys {out}`")
    else:
        os.makedirs(authorized, exist_ok=True)
        lpub, _ = zmq.auth.create_certificates(learner, "learner")
        os.makedirs(os.path.join(policy, "authorized"), exist_ok=True)
        zmq.auth.create_certificates(policy, "policy")
    folders = [] if add else [learner, policy]
    ppub = os.path.join(policy, "policy.key")
    for role, n in (("actor", actors), ("client", clients)):
        names = os.listdir(authorized) + os.listdir(out)  # a revoked key's folder keeps its number taken
        taken = [int(m[1]) for f in names if (m := re.fullmatch(rf"{role}(\d+)(?:\.key)?", f))]
        first = max(taken, default=0) + 1
        for i in range(first, first + n):
            folder = os.path.join(out, f"{role}{i}")
            os.makedirs(folder, exist_ok=False)  # never over another pair
            pub, secret = zmq.auth.create_certificates(folder, f"{role}{i}")
            if role == "client" and os.path.isfile(ppub):  # the policy service lists clients, and they know its key
                shutil.copy(pub, os.path.join(policy, "authorized", os.path.basename(pub)))
                shutil.copy(ppub, os.path.join(folder, "policy.key"))
            shutil.move(pub, os.path.join(authorized, os.path.basename(pub)))  # the learner lists it
            shutil.copy(lpub, os.path.join(folder, "learner.key"))
            folders.append(folder)
    for f in glob.glob(os.path.join(out, "**", "*.key_secret"), recursive=True):
        os.chmod(f, 0o600)
    return folders


def _load(path: str, want_secret: bool) -> tuple:
    try:
        public, secret = zmq.auth.load_certificate(path)
    except (OSError, ValueError) as e:
        raise KeysError(f"cannot read the key file {path}: {e}") from None
    if want_secret and secret is None:
        raise KeysError(f"{path} holds no secret key; give the .key_secret file made by `doomfleet keys`")
    return public, secret


def _own_pair(folder: str, beside: str, what: str) -> tuple:
    """(public, secret) of the one *.key_secret in folder, which must also hold `beside`."""
    secret_files = glob.glob(os.path.join(folder, "*.key_secret"))
    if len(secret_files) != 1 or not os.path.exists(os.path.join(folder, beside)):
        raise KeysError(f"{folder} is not {what} key folder (one *.key_secret and {beside}); "
                        f"make one with `doomfleet keys OUT`")
    return _load(secret_files[0], True)


def server_keys(folder: str, authorized: str = "") -> ServerKeys:
    """The learner's keys from a folder made by `doomfleet keys` (OUT/learner), and the public
    keys it admits: those in `authorized` (a folder of *.key files, such as a Kubernetes Secret
    of them mounted whole), else in FOLDER/authorized."""
    if authorized:
        if not os.path.isdir(authorized):
            raise KeysError(f"{authorized} is not a folder of authorized public keys (*.key files)")
        public, secret = _own_pair(folder, "learner.key_secret", "a learner")
        return ServerKeys(public, secret, authorized)
    public, secret = _own_pair(folder, "authorized", "a learner")
    return ServerKeys(public, secret, os.path.join(folder, "authorized"))


def client_keys(folder: str, server: str = "learner.key") -> ClientKeys:
    """An actor's or client's keys (OUT/actor1 or OUT/client1): its own secret key and the
    public key of the server it talks to (`server`: learner.key, or a client's policy.key for
    `doomfleet serve --keys OUT/policy`)."""
    public, secret = _own_pair(folder, server, "an actor or client")
    server_public, _ = _load(os.path.join(folder, server), False)
    return ClientKeys(public, secret, server_public)


def authorized_keys(folder: str) -> tuple[set, set]:
    """(actors' keys, policy clients' keys), z85-encoded, of an `authorized/` folder: every
    `*.key` file in it; those whose name starts with `client` are policy clients'."""
    actors, clients = set(), set()
    for path in sorted(glob.glob(os.path.join(folder, "*.key"))):
        public, _ = _load(path, False)
        (clients if os.path.basename(path).startswith("client") else actors).add(public)
    return actors, clients


class _Admits:
    """The ZAP handler's rule: on the learner's own sockets (ACTORS) only actors' keys, on the
    policy service's (CLIENTS) actors' and clients' keys."""

    def __init__(self, folder: str):
        self.actors, self.clients = authorized_keys(folder)

    def callback(self, domain: str, key: bytes) -> bool:
        return key in self.actors or (domain == CLIENTS and key in self.clients)


def authenticator(ctx: zmq.Context, keys: ServerKeys) -> ThreadAuthenticator:
    """Starts the ZAP handler that admits only the authorized public keys (on this context),
    each to the sockets of its role (a socket's ZAP domain: ACTORS or CLIENTS)."""
    auth = ThreadAuthenticator(ctx)
    auth.start()
    admits = _Admits(keys.authorized)
    for domain in (ACTORS, CLIENTS, "*"):
        auth.configure_curve_callback(domain=domain, credentials_provider=admits)
    return auth


def as_server(sock: zmq.Socket, keys: ServerKeys | None) -> None:
    if keys is not None:
        sock.curve_secretkey = keys.secret
        sock.curve_publickey = keys.public
        sock.curve_server = True


def as_client(sock: zmq.Socket, keys: ClientKeys | None) -> None:
    if keys is not None:
        sock.curve_secretkey = keys.secret
        sock.curve_publickey = keys.public
        sock.curve_serverkey = keys.server
