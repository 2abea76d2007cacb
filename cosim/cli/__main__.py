from cosim.cli.commands import console

console()
