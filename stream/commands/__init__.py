"""One module per `gesturecast` subcommand: `register(sub)` adds its parser, `run(args)` does the job.
`_signals` is their shared stop-on-Ctrl-C helper, not a subcommand."""
