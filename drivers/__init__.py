"""Lidar drivers: serial bytes → frames → `estimator.scan.Scan`.

    transport.py      the only pyserial user (`SerialTransport`); errors → `errors.DeviceError`
    rplidar.py        Slamtec RPLIDAR codec (requests, descriptors, nodes, express/dense capsules)
    ld06.py           LDROBOT LD06/LD19 codec (47-byte packets, CRC-8)
    hokuyo.py         Hokuyo SCIP 2.0 codec (2/3/4-char values, line checksums, MD/GD, VV/PP/II)
    assembly.py       samples → revolutions → Scan (laser frame, CCW; stamps; beam times)
    *_driver.py       one driver per family; `driver.make_driver(model, port)` builds them
    capture.py        raw byte captures (record, read back)
    fake/             fake devices on ptys (simulated warehouse, faults, capture replay)
    sim/              the warehouse world simulator behind the fakes
    carmen.py         the CARMEN log reader

Codecs are pure (no I/O) and never raise on bad bytes; they count and resync.
"""
