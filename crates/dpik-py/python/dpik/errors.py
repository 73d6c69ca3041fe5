"""The exceptions dpik raises. Each carries the Rust library's message, which
names the file, link, joint, task or value at fault."""


class DpikError(Exception):
    """Base of every error dpik raises."""


class UrdfError(DpikError):
    """A URDF that cannot be read or is not a tree dpik can drive."""


class UnknownNameError(DpikError, LookupError):
    """A link, joint or task that the robot does not have; the message lists
    those it has."""


class InvalidInputError(DpikError, ValueError):
    """An argument of the wrong shape, a non-finite value, a value out of its
    range (negative weight or damping, …). Also a `ValueError`."""


class FaultError(DpikError):
    """A PCU raised a fault during a tick (a timeout, a non-finite message, a
    bad tick number, a panic); every joint commanded zero velocity."""


class TransportError(DpikError):
    """The message transport (iceoryx2 shared memory, channels, threads) failed."""


class ClosedError(DpikError):
    """The runtime was closed."""


class WrongThreadError(DpikError):
    """A `Runtime` used from a thread other than the one that made it (its
    shared-memory ports cannot move between threads)."""


class InternalError(DpikError):
    """A bug in dpik: its Rust code panicked. The message is the panic's;
    the call did nothing more (a runtime it happened in is faulted)."""


__all__ = [
    "DpikError",
    "UrdfError",
    "UnknownNameError",
    "InvalidInputError",
    "FaultError",
    "TransportError",
    "ClosedError",
    "WrongThreadError",
    "InternalError",
]
