from rvzcli.cli import main

main()
