"""One module per command group; each defines `app` (see `voyageur.cli.GROUPS`)."""
