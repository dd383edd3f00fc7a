"""Named configurations (hloc's `confs` dicts): the one way a stage turns a conf argument into
settings."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from coquad.errors import CoquadError

DEFAULT = "default"


class ConfError(CoquadError):
    """An unknown configuration name or setting."""


def resolve_conf(
    confs: Mapping[str, Mapping[str, Any]],
    conf: str | Mapping[str, Any] | None = None,
    default: str = DEFAULT,
    what: str = "conf",
) -> dict:
    """The settings a conf argument means, as a new dict the caller may change.

    - None: the `default` conf;
    - a name: that conf (an unknown name is a ConfError listing the names);
    - a mapping: its settings over the `default` conf's, so a caller gives only what differs (a
      setting the default conf does not have is a ConfError: a typo must not be ignored).
    """
    if default not in confs:
        raise ConfError(f"{what}: no {default!r} configuration (have: {', '.join(confs)})")
    if conf is None:
        conf = default
    if isinstance(conf, str):
        if conf not in confs:
            raise ConfError(f"unknown {what} {conf!r} (have: {', '.join(confs)})")
        return dict(confs[conf])
    if not isinstance(conf, Mapping):
        raise ConfError(f"{what} must be a configuration name or a dict of settings, got {type(conf).__name__}")
    unknown = sorted(set(conf) - set(confs[default]))
    if unknown:
        raise ConfError(f"{what}: unknown setting(s) {', '.join(unknown)} (known: {', '.join(confs[default])})")
    return {**confs[default], **conf}
