"""Who may do what on ``bench serve``: ``rights.toml`` (written by ``bench secure init --user``).

::

    submit = ["alice", "bob", "operator"]      # fly simulation jobs
    submit_hardware = ["alice", "operator"]    # queue jobs on the rig / a vehicle
    arm = ["operator"]                         # confirm a hardware job, so it arms
    cancel_any = ["operator"]                  # cancel other identities' jobs (everyone may cancel their own)

``"*"`` stands for every identity the router lets in. The router authenticates (mutual TLS: the
certificate's common name is the identity, and the ACL lets it ask only under its own name); this
table authorises, so a refusal is a clear answer rather than a query the router drops. Without
``--secure`` (loopback only) identities are claimed, not proven: the loopback default lets every
identity submit, and only ``operator`` arm and cancel others' jobs.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path

from bus.topics import validate_name

RIGHTS = ("submit", "submit_hardware", "arm", "cancel_any")
ANYONE = "*"


class RightsError(ValueError):
    """A rights file that cannot be used; the message names the file and the key."""


@dataclass(frozen=True, slots=True)
class Rights:
    """The identities holding each right (:data:`ANYONE` for all)."""

    holders: dict[str, frozenset[str]]
    source: str

    def may(self, identity: str, right: str) -> bool:
        if right not in RIGHTS:
            raise ValueError(f"unknown right {right!r}")
        held = self.holders.get(right, frozenset())
        return ANYONE in held or identity in held

    def refusal(self, identity: str, right: str, what: str) -> str:
        return f"identity {identity!r} may not {what} (right {right!r} in {self.source})"

    @classmethod
    def loopback_default(cls) -> Rights:
        return cls(
            {
                "submit": frozenset({ANYONE}),
                "submit_hardware": frozenset({ANYONE}),
                "arm": frozenset({"operator"}),
                "cancel_any": frozenset({"operator"}),
            },
            "the loopback default (no --rights file)",
        )

    @classmethod
    def load(cls, path: str | Path) -> Rights:
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text(encoding="utf-8"))
        except OSError as exc:
            raise RightsError(f"{p}: cannot read ({exc.strerror})") from None
        except tomllib.TOMLDecodeError as exc:
            raise RightsError(f"{p}: not TOML ({exc})") from None
        holders: dict[str, frozenset[str]] = {}
        for key, value in data.items():
            if key not in RIGHTS:
                raise RightsError(f"{p}: unknown key {key!r} (rights: {', '.join(RIGHTS)})")
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise RightsError(f"{p}: key {key!r} must be a list of identities")
            for name in value:
                if name != ANYONE:
                    try:
                        validate_name(name, "identity")
                    except ValueError as exc:
                        raise RightsError(f"{p}: key {key!r}: {exc}") from None
            holders[key] = frozenset(value)
        return cls(holders, str(p))


def add_submitters(text: str, names: list[str]) -> str:
    """``rights.toml`` text with ``names`` added to its ``submit`` list (the rest kept as written)."""
    if not names:
        return text
    data = tomllib.loads(text)
    have = list(data.get("submit", []))
    extra = ", ".join(f'"{n}"' for n in names if n not in have)
    if not extra:
        return text
    if "submit" not in data:
        return text.rstrip("\n") + f"\nsubmit = [{extra}]\n"
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.split("=")[0].strip() == "submit" and "]" in line:  # the one-line form written above
            head, _, rest = line.partition("]")
            lines[i] = f"{head}{', ' if have else ''}{extra}]{rest}"
            return "\n".join(lines) + "\n"
    data["submit"] = have + [n for n in names if n not in have]  # any other layout: rewritten
    return "".join(f"{k} = [{', '.join(chr(34) + v + chr(34) for v in vs)}]\n" for k, vs in data.items())


def rights_toml(users: list[str], operators: list[str]) -> str:
    """The default ``rights.toml`` of ``bench secure init``: users submit (simulation only),
    operators do everything."""
    q = ", ".join
    everyone = [*users, *operators]
    return (
        '# who may do what on `bench serve` (docs/service.md); "*" = every identity\n'
        f"submit = [{q(repr(u) for u in everyone)}]\n"
        f"submit_hardware = [{q(repr(u) for u in operators)}]\n"
        f"arm = [{q(repr(u) for u in operators)}]\n"
        f"cancel_any = [{q(repr(u) for u in operators)}]\n"
    ).replace("'", '"')
