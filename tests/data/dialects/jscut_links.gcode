; jscut-like output, hand-written fixture
G21         ; Set units to mm
G90         ; Absolute positioning
G1 Z2.5400 F2540      ; Move to clearance level
; Path 0
; Rapid to initial position
G1 X5.0000 Y5.0000 F2540
G1 Z0.0000
; plunge
G1 Z-0.5000 F254
; cut
G1 X35.0000 Y5.0000 F1000
G1 X35.0000 Y25.0000 F1000
G1 X5.0000 Y25.0000 F1000
G1 X5.0000 Y5.0000 F1000
; Retract
G1 Z2.5400 F2540
; Path 1
; Rapid to initial position
G1 X5.0000 Y5.0000 F2540
G1 Z0.0000
; plunge
G1 Z-1.0000 F254
; cut
G1 X35.0000 Y5.0000 F1000
G1 X35.0000 Y25.0000 F1000
G1 X5.0000 Y25.0000 F1000
G1 X5.0000 Y5.0000 F1000
; Retract
G1 Z2.5400 F2540
M2
