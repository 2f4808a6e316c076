from cpgtool.cli import main

main()
