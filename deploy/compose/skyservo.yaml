# Settings of every container of the compose stack (mounted at /etc/skyservo/skyservo.yaml,
# SKYSERVO_CONFIG). The environment overrides them as everywhere (common/config.py):
# SKYSERVO_VEHICLE, SKYSERVO_ROUTER, SKYSERVO_TIMING, SKYSERVO__<section>__<key>=<value>.
vehicle: uav1
zenoh:
  # the endpoint (tls/router:7447, the router's service name) and the credentials come from each
  # container's ZENOH_CONFIG=/run/secrets/<role>.json5 (skyservo secrets init)
  # a container can start before the router answers: it exits after this and compose restarts it
  connect_timeout_ms: 5000
timing:
  mode: lockstep                 # the compose flight: deterministic, whatever the machine's load
  frame_period_s: 0.1
sim:
  # containers on 2 shared cores: a cold first frame (model load, first render) can take seconds
  lockstep_timeout_s: 10.0
perception:
  mask_backend: learned          # the network on ONNX Runtime (models/boc_saliency.onnx in the image)
  inference: onnx
  # absolute: the image holds the ONNX export only (a relative path is looked up beside the code)
  model_path: /app/models/boc_saliency.onnx
