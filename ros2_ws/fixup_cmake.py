"""Rewrite the manylinux build paths baked into the ROS wheels' CMake exports.

The wheels were built in a manylinux image; their exported targets name
/opt/python/cp311-cp311/... include directories that do not exist here, so CMake refuses
them. Point those at this interpreter's include dir and numpy's. Idempotent.
"""

import pathlib
import sys
import sysconfig

import numpy

OLD_NUMPY = '/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include'
OLD_PYTHON = '/opt/python/cp311-cp311/include/python3.11'


def main(venv):
    new_python = sysconfig.get_paths()['include']
    new_numpy = numpy.get_include()
    changed = 0
    for path in pathlib.Path(venv, 'share').rglob('*.cmake'):
        text = path.read_text(errors='surrogateescape')
        if OLD_NUMPY not in text and OLD_PYTHON not in text:
            continue
        text = text.replace(OLD_NUMPY, new_numpy).replace(OLD_PYTHON, new_python)
        path.write_text(text, errors='surrogateescape')
        changed += 1
    print(f'bootstrap: CMake fix-up rewrote {changed} files')


if __name__ == '__main__':
    main(sys.argv[1])
