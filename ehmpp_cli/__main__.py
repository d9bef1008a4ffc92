from ehmpp_cli.main import run

run()
