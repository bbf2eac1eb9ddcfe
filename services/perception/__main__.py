from common.service import Service, parse
from services.perception.node import Perception


def main(argv=None):
    cfg, _ = parse("services.perception", "Perception: optical flow (OpenCV DIS) and the Building-of-Concern "
                   "mask from the forward camera. Config section `perception`.", argv)
    svc = Service("perception", cfg)
    node = Perception(svc)
    svc.spin(node.step)


if __name__ == "__main__":
    main()
