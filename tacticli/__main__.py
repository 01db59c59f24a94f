from tacticli.cli.main import main

main()
