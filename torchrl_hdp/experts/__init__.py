# The Push-T demonstrator needs the optional `pusht` extra (pymunk, shapely): import it lazily.


def __getattr__(name: str):
    if name == "PushTExpert":
        from .pusht import PushTExpert

        return PushTExpert
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
