"""The co-simulation core, in the order a run goes through it.

- :mod:`.ssp_loader`: an ``.ssp`` (or an ``.ssd`` beside its FMUs) unpacked into a private folder
  with limits, its XML read and schema-checked, without trusting anything it says yet;
- :mod:`.plan`: the typed plan of a run, checked against the FMUs' model descriptions before any
  FMU is loaded (components, periods in integer ticks, connections, parameter bindings, columns);
- :mod:`.fmu_access`: one FMU instance, its FMI calls through raw ctypes prototypes;
- :mod:`.algorithm`: the one stepping loop, run by every process of a run;
- :mod:`.parallel`: the processes of a run (one or more stepping processes and the supervisor
  that assembles their rows, handles Ctrl-C and crashes);
- :mod:`.observers`: what receives the assembled rows (in memory, a results file, progress).
"""
