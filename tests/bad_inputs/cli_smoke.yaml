# The CLI's own argument errors (argparse); H1's cli_config.yaml holds the config cases.
cases:
  - {id: train-without-config, kind: cli, args: [train], match: "the following arguments are required: config"}
  - {id: unknown-command, kind: cli, args: [trian], match: "invalid choice: 'trian'"}
