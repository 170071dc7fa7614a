"""Write the default MJCF models (n = 6, every ground, both friction cases) into snakemj/model/xml/ (package data)."""

from __future__ import annotations

import dataclasses

from snakemj.model.export import default_model_path, model_xml
from snakemj.model.mjcf import GROUNDS
from snakemj.params import FRICTION_CASES, Robot


def main() -> None:
    for ground in GROUNDS:
        for friction in FRICTION_CASES:
            robot = dataclasses.replace(Robot(), friction=friction)
            path = default_model_path(robot, ground)
            path.write_text(model_xml(robot, ground))
            print(path)


if __name__ == "__main__":
    main()
