"""What the client raises: a refusal by the daemon (with its wire status), no daemon, a full
daemon, a missing service."""

from . import wire


class DaemonError(RuntimeError):
    """The daemon refused a request; `status` is the wire status code."""

    def __init__(self, status):
        self.status = status
        super().__init__(f"the daemon refused the request: {wire.STATUS.get(status, status)}")


class NotServed(RuntimeError):
    """No daemon serves the database."""


class Full(RuntimeError):
    """The daemon serves the database but has no room for another client."""

    def __init__(self, name, limit):
        self.limit = limit
        super().__init__(
            f"the latticedb daemon serving {name!r} is full at {limit} clients; try again later"
        )


class MissingService(RuntimeError):
    """The daemon serving the database has no usable service of this kind."""


def check_status(header):
    if header.status != 0:
        raise DaemonError(header.status)
