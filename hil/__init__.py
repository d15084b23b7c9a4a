"""The harness: R13-H test procedure, closed loop (in-process and over CAN), checks, reports, CLI."""
