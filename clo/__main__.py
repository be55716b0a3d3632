from clo.cli import main

main()
