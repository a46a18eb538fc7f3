# The paper's severity set: chamber 3, puncture diameters 0 (none), 0.51, 1.06, 1.30 and
# 2.00 mm, 50 episodes each, severity protocol (four deflation pulses) with pressure.
# Diameters grow block by block, as a needle can only widen a hole.
name: paper-severity
description: Severity. Chamber 3 with holes of 0, 0.51, 1.06, 1.30 and 2.00 mm.
protocol: severity
order: interleaved
shuffle_seed: 0
blocks:
  - name: diameter-0.00
    condition: {punctures: {}, contact: false}
    chambers: [3]
    repetitions: 50
    prompt: Make sure chamber 3 is intact, then press Enter
  - name: diameter-0.51
    condition: {punctures: {3: 0.51}, contact: false}
    chambers: [3]
    repetitions: 50
    prompt: Widen the hole in chamber 3 with the 0.51 mm needle, then press Enter
  - name: diameter-1.06
    condition: {punctures: {3: 1.06}, contact: false}
    chambers: [3]
    repetitions: 50
    prompt: Widen the hole in chamber 3 with the 1.06 mm needle, then press Enter
  - name: diameter-1.30
    condition: {punctures: {3: 1.30}, contact: false}
    chambers: [3]
    repetitions: 50
    prompt: Widen the hole in chamber 3 with the 1.30 mm needle, then press Enter
  - name: diameter-2.00
    condition: {punctures: {3: 2.00}, contact: false}
    chambers: [3]
    repetitions: 50
    prompt: Widen the hole in chamber 3 with the 2.00 mm needle, then press Enter
