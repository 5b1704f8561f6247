"""`v2x emulate`: a whole V2X run as separate processes over real Zenoh.

- options.py: `EmulateOptions`, what a run is asked to do;
- orchestrator.py: `emulate(options)`, which starts, runs and stops the processes;
- children.py: the embedded router and the channel processes;
- report.py: the report, folded from every process's event log.
"""
