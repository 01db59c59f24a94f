from tacticli._entry import main

main()
