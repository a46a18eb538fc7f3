# Dataset 2 of the paper: multi-chamber failure. Chamber 4 is perturbed while chambers 3
# and 5 are punctured; 99 episodes, 49 with chamber 4 working and 50 with it punctured too.
name: paper-dataset2
description: Multi-chamber failure. Chamber 4 perturbed while chambers 3 and 5 are punctured.
protocol: localisation
order: interleaved
shuffle_seed: 0
blocks:
  - name: neighbours-punctured
    condition: {punctures: {3: 1.06, 5: 1.06}, contact: false}
    chambers: [4]
    repetitions: 49
    prompt: Puncture chambers 3 and 5 with the 1.06 mm needle (chamber 4 stays intact), then press Enter
  - name: chamber-4-punctured
    condition: {punctures: {3: 1.06, 4: 1.06, 5: 1.06}, contact: false}
    chambers: [4]
    repetitions: 50
    prompt: Puncture chamber 4 too with the 1.06 mm needle, then press Enter
