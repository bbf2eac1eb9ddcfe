"""`python -m services.perception`: the perception service."""
from common.service import main
from services.perception.node import Perception

if __name__ == "__main__":
    main("perception", "services.perception", "Perception: optical flow (OpenCV DIS) and the Building-of-Concern "
         "mask from the forward camera. Config section `perception`.", lambda svc, args: Perception(svc))
