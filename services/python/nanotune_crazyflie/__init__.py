"""nanotune's Crazyflie parts (docs/hardware.md).

link: the drone's state estimate through Bitcraze's cflib, one line per sample on
      stdout, read by `nanotune bridge crazyflie`, which maps the clock and publishes.
fake: a Crazyflie to cflib over UDP (the firmware's software-in-the-loop transport)
      that plays a flight log's odometry; `nanotune bridge crazyflie-sim`.
flight_log: the odometry of a nanotune flight log (.lcmlog).
"""
