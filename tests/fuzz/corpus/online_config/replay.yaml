source: {kind: replay, sequence: rec}
duration_s: 4
