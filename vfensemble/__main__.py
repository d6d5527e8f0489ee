from vfensemble.cli import main

main()
