# Public example of Kalibr's flat IMU configuration file, copied verbatim (below this header) from
#   ethz-asl/kalibr, working_directory/imu.yaml, commit fbc8136655348d64b46e4dac1255d1e178ddde1c
#   https://github.com/ethz-asl/kalibr/blob/fbc8136655348d64b46e4dac1255d1e178ddde1c/working_directory/imu.yaml
# Kalibr is BSD-3-Clause licensed. Format: https://github.com/ethz-asl/kalibr/wiki/IMU-Noise-Model
# Used by tests/test_kalibr.py (load of a real-world file gives the right numbers).
#Accelerometers
accelerometer_noise_density: 1.86e-03   #Noise density (continuous-time)
accelerometer_random_walk:   4.33e-04   #Bias random walk

#Gyroscopes
gyroscope_noise_density:     1.87e-04   #Noise density (continuous-time)
gyroscope_random_walk:       2.66e-05   #Bias random walk

rostopic:                    /imu0      #the IMU ROS topic
update_rate:                 500.0      #Hz (for discretization of the values above)

