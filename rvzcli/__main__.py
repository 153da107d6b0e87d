from rvzcli.cli import app

app()
