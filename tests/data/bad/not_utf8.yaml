name: café
time: {duration: 1.0}
