uint8 FLIGHT_STATUS_STOPED = 0
uint8 FLIGHT_STATUS_ON_GROUND = 1
uint8 FLIGHT_STATUS_ON_AIR = 2

std_msgs/Header header  
uint8 flight_status