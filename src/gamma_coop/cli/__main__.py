from gamma_coop.cli.app import app

app()
