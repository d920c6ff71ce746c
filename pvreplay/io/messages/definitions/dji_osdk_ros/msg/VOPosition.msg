Header header
float32 x
float32 y
float32 z
uint8   xHealth
uint8   yHealth
uint8   zHealth