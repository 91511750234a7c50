"""Run logs in MCAP: record, read, replay, re-simulate, report and convert CAN traffic.

What a log holds is described in `layout`; `recorder` writes logs off the control thread,
`log_reader` reads them (complete or cut short), and each tool has its own module.
"""
