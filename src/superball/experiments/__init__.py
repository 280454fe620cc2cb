"""Every study of the thesis and the commands around them (floor 6, above the algorithms).

:mod:`.registry` lists them (command, config, thesis figure/table, smoke run); :mod:`.configs` holds
their typed configs; one module per group of studies runs them into a run folder.
"""
