"""Run outputs: MCAP logs (signals + Foxglove 3D scene), videos, figures, run folders."""
