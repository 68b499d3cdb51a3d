"""`ksyn security init DIR`: a CA and one certificate per role for an authenticated cell.

    ksyn security init certs                         # every role
    ksyn security init certs --roles runner,hand     # only these (a CA already in DIR is kept)
    ksyn serve hand --plugin sim --listen tls/127.0.0.1:7447 --security certs
    ksyn run tasks/mount_bulb.yaml --connect tls/127.0.0.1:7447 --security certs

Writes DIR/ca.pem, DIR/ca.key and, per role, DIR/<role>.pem and DIR/<role>.key (keys mode 0600;
the common name of each certificate is its role, which the access table matches). Keep ca.key off
the cell's machines once every role has its certificate.
"""

from __future__ import annotations

import argparse
import json

from ksyn_runtime.hookspecs import CommandSpec


def _configure_init(p: argparse.ArgumentParser) -> None:
    from ksyn_runtime.bus.security import DEFAULT_DAYS, ROLES

    p.add_argument("dir", metavar="DIR", help="folder for the certificates (created, mode 0700)")
    p.add_argument("--roles", default=",".join(ROLES), metavar="R1,R2",
                   help=f"comma-separated roles (default: all of {','.join(ROLES)})")
    p.add_argument("--days", type=int, default=DEFAULT_DAYS, help=f"validity in days (default {DEFAULT_DAYS})")
    p.add_argument("--force", action="store_true", help="replace existing files, the CA included")
    p.add_argument("--host", action="append", default=[], metavar="NAME",
                   help="another host name or IP the certificates are valid for (a cell with --allow-remote; "
                        "127.0.0.1 and localhost always are; repeatable)")
    p.add_argument("--json", action="store_true", help="print the files written as one JSON object")


def _run_init(args: argparse.Namespace) -> int:
    from ksyn_runtime.bus.security import init_dir

    roles = tuple(r.strip() for r in args.roles.split(",") if r.strip())
    written = init_dir(args.dir, roles, days=args.days, force=args.force, hosts=tuple(args.host))
    if args.json:
        print(json.dumps({"status": "OK", "dir": str(args.dir), "roles": list(roles),
                          "files": [str(p) for p in written]}))
        return 0
    print(f"ksyn security: wrote {len(written)} files in {args.dir} for roles {', '.join(roles)}")
    return 0


COMMANDS = [
    CommandSpec(path=("security", "init"), help="create a CA and one certificate per role (TLS, access control)",
                description=__doc__, configure=_configure_init, run=_run_init),
]
