from sideslip_cli.cli import main

main()
