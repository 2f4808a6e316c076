from cpgtool.entry_point import main

main()
