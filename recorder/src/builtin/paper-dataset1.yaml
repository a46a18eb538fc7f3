# Dataset 1 of the paper (section III-C; docs/design.md, "Datasets"): single-chamber punctures.
# 1388 episodes: 682 working (4 x 97 + 3 x 98) and 706 punctured (6 x 101 + 100), about
# 100 per chamber and case. The paper does not give Dataset 1's hole size: 1.06 mm, the
# middle of its severity needles.
name: paper-dataset1
description: Single chamber. Chambers 1-7, each working and then punctured (1.06 mm).
protocol: localisation
order: interleaved
shuffle_seed: 0
blocks:
  - name: working
    condition: {punctures: {}, contact: false}
    chambers: [1, 2, 3, 4, 5, 6, 7]
    repetitions: {1: 97, 2: 98, 3: 97, 4: 98, 5: 97, 6: 98, 7: 97}
    prompt: Make sure every chamber is intact and the tip hangs free, then press Enter
  - name: punctured-1
    condition: {punctures: {1: 1.06}, contact: false}
    chambers: [1]
    repetitions: 101
    prompt: Puncture chamber 1 with the 1.06 mm needle (only chamber 1 is punctured), then press Enter
  - name: punctured-2
    condition: {punctures: {2: 1.06}, contact: false}
    chambers: [2]
    repetitions: 101
    prompt: Puncture chamber 2 with the 1.06 mm needle (only chamber 2 is punctured), then press Enter
  - name: punctured-3
    condition: {punctures: {3: 1.06}, contact: false}
    chambers: [3]
    repetitions: 101
    prompt: Puncture chamber 3 with the 1.06 mm needle (only chamber 3 is punctured), then press Enter
  - name: punctured-4
    condition: {punctures: {4: 1.06}, contact: false}
    chambers: [4]
    repetitions: 101
    prompt: Puncture chamber 4 with the 1.06 mm needle (only chamber 4 is punctured), then press Enter
  - name: punctured-5
    condition: {punctures: {5: 1.06}, contact: false}
    chambers: [5]
    repetitions: 101
    prompt: Puncture chamber 5 with the 1.06 mm needle (only chamber 5 is punctured), then press Enter
  - name: punctured-6
    condition: {punctures: {6: 1.06}, contact: false}
    chambers: [6]
    repetitions: 101
    prompt: Puncture chamber 6 with the 1.06 mm needle (only chamber 6 is punctured), then press Enter
  - name: punctured-7
    condition: {punctures: {7: 1.06}, contact: false}
    chambers: [7]
    repetitions: 100
    prompt: Puncture chamber 7 with the 1.06 mm needle (only chamber 7 is punctured), then press Enter
