"""Figures: matplotlib with the off-screen Agg backend (runs on machines without a display)."""


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend, imported on first use (studies import it lazily)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
