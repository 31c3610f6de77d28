"""One module per `semarflow` subcommand (HELP, add_arguments, run)."""
