"""The exceptions of the gfimu package: one base class, GfimuError."""


class GfimuError(Exception):
    """Base of every error this package raises.

    The message says what failed and where: the socket path, the
    daemon's own ERROR text, or FILE:LINE: column 'NAME' for a CSV.
    """


class ConnectError(GfimuError):
    """The socket cannot be connected to (no daemon, no permission).

    ``path`` is the socket path and ``errno`` the failing errno.
    """

    def __init__(self, message, path, errno=None):
        super().__init__(message)
        self.path = path
        self.errno = errno


class DaemonError(GfimuError):
    """gfimud replied ERROR; ``message`` is its text, unchanged."""

    def __init__(self, message):
        super().__init__("gfimud: " + message)
        self.message = message


class ProtocolTimeout(GfimuError):
    """No reply (or, watching, no state) within the timeout."""


class ConnectionClosed(GfimuError):
    """gfimud closed the connection (it exited, or dropped this client)."""


class CsvError(GfimuError):
    """A log or estimate CSV that cannot be read.

    The message is ``FILE:LINE: column 'NAME': reason``, the form the
    C++ readers use; ``path`` and ``line`` (1-based, comments and header
    counted) are attributes too.
    """

    def __init__(self, message, path, line=None):
        super().__init__(message)
        self.path = path
        self.line = line
