# Scan only, from a real GigE Vision laser profiler, or from the emulator:
#   pipeline serve gige-fake &                                  # Aravis's emulator dressed as the C5
#   pipeline scan recipes/hardware/gige_scan.yaml --out scan/   # scan.ply, profiles.npz, scan.json
#   pipeline run recipes/hardware/gige_scan.yaml
# On the line: set `device:` to the sensor's ID, serial or address, TriggerMode On with the encoder as
# TriggerSource, and add the cell's plc: block (docs/hardware.md, "Laser profiler").
schema_version: 3
name: gige_scan
seed: 0
variant:
  name: default
  side: left
cell:
  line_scanner:
    plugin: gige_profiler
    params:
      device: Aravis-Fake-C5EMU01      # the emulator's ID; a C5 is e.g. its serial or 192.168.2.10
      packet_size: 8192                # loopback carries jumbo frames; on a NIC without them use 1500
      features:                        # GenICam names, checked against the device at connect, set in order
        CameraMode: CenterOfGravity
        PixelFormat: Mono16
        OffsetX: 0
        Width: 2048
        AoiHeight: 330
        AoiOffsetY: 379
        AoiThreshold: 120
        NumSubPixel: 6
        EnableDC0: true                # intensity
        EnableDC1: false
        EnableDC2: true                # sub-pixel position (0: no peak)
        ProfilesPerFrame: 16           # after the channels: the frame is 16 x 2 rows
        ExposureTime: 100.0            # us
        TriggerMode: "Off"             # free run; on the line: On, TriggerSource: Encoder0
        AcquisitionFrameRate: 1000.0   # profiles/s: 100 mm/s axis over 0.1 mm pitch
      scan_length_mm: 72.0
      profile_pitch_mm: 0.1
      scan_speed_mm_s: 100.0
      frame_timeout_s: 0.5
stages:
  - {kind: scanner, plugin: line_scan, name: scan, params: {min_points: 1000, rescans: 1}}
