"""The main job (`make demo`): placeholder until the scripted scenario lands."""

import argparse
import sys


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='demo', description='arm2r demo (placeholder)')
    parser.add_argument('--real-time', action='store_true', help='run at real-time speed')
    parser.parse_args(sys.argv[1:] if argv is None else argv[1:])
    print('arm2r demo: not implemented yet')
    return 0


if __name__ == '__main__':
    sys.exit(main())
